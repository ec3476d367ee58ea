#!/usr/bin/env python3
"""Runs the Python example of README.md as a notebook user would: the
```python blocks of its "From Python" section, in order, in one namespace,
in a fresh temporary folder (the example writes runs/ there).

Usage: python readme_example.py [README.md]
Needs the shearjam package installed and the `shearjam` binary on PATH.
"""

import os
import re
import sys
import tempfile
from pathlib import Path

# As in a notebook: the installed package, not the source folder beside
# this script (which lacks the compiled module).
_here = Path(__file__).resolve().parent
sys.path = [p for p in sys.path if Path(p or ".").resolve() != _here]


def blocks(readme):
    text = Path(readme).read_text(encoding="utf-8")
    m = re.search(r"^## From Python\n(.*?)(?=^## )", text, flags=re.S | re.M)
    if not m:
        sys.exit("%s: no '## From Python' section" % readme)
    found = re.findall(r"^```python\n(.*?)^```", m.group(1), flags=re.S | re.M)
    if not found:
        sys.exit("%s: the 'From Python' section has no ```python block" % readme)
    return found


def main():
    readme = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parents[1] / "README.md")
    code = blocks(readme.resolve())
    with tempfile.TemporaryDirectory(prefix="shearjam-readme-") as tmp:
        os.chdir(tmp)
        namespace = {"__name__": "__main__"}
        for i, block in enumerate(code, 1):
            print("# --- README block %d of %d" % (i, len(code)), flush=True)
            exec(compile(block, "%s (python block %d)" % (readme, i), "exec"), namespace)
    print("the README's Python example ran (%d blocks)" % len(code))


if __name__ == "__main__":
    main()
