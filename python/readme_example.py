#!/usr/bin/env python3
"""Runs the Python example of python/README.md as a notebook user would: the
```python blocks of its "From Python" section, in order, in one namespace,
in a fresh temporary folder (the example writes runs/ there).

First it checks that this Python's environment is as the section's install
block makes it: the package installed with the extras its `pip install`
line names (their requirements importable), and the `shearjam` found on
PATH being the command that the installed package put beside this Python
(its console script), not a binary from elsewhere.

Usage: python readme_example.py [python/README.md]
"""

import os
import re
import shutil
import sys
import sysconfig
import tempfile
from pathlib import Path

# As in a notebook: the installed package, not the source folder beside
# this script (which lacks the compiled module).
_here = Path(__file__).resolve().parent
sys.path = [p for p in sys.path if Path(p or ".").resolve() != _here]


def section(readme):
    text = Path(readme).read_text(encoding="utf-8")
    m = re.search(r"^## From Python\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    if not m:
        sys.exit("%s: no '## From Python' section" % readme)
    return m.group(1)


def blocks(readme):
    found = re.findall(r"^```python\n(.*?)^```", section(readme), flags=re.S | re.M)
    if not found:
        sys.exit("%s: the 'From Python' section has no ```python block" % readme)
    return found


def install_extras(readme):
    """The extras of the first `pip install ... ./python[EXTRAS]` line of the
    section's first ```bash block."""
    bash = re.search(r"^```bash\n(.*?)^```", section(readme), flags=re.S | re.M)
    if not bash:
        sys.exit("%s: the 'From Python' section has no ```bash install block" % readme)
    for line in bash.group(1).splitlines():
        m = re.match(r"\s*pip install\s+[\"']?\./python(?:\[([^\]]*)\])?", line)
        if m:
            return [e.strip() for e in (m.group(1) or "").split(",") if e.strip()]
    sys.exit("%s: the install block has no `pip install ./python` line" % readme)


def check_environment(readme):
    """This environment is the README's: the extras' requirements import,
    and `shearjam` on PATH is the package's console script."""
    from importlib import metadata

    dist = metadata.distribution("shearjam")
    for extra in install_extras(readme):
        wanted = [r for r in (dist.requires or []) if "extra == \"%s\"" % extra in r
                  or "extra == '%s'" % extra in r]
        if not wanted:
            sys.exit("the README installs shearjam[%s], which the package does not define" % extra)
        for req in wanted:
            name = re.match(r"[A-Za-z0-9_.-]+", req).group(0)
            try:
                metadata.version(name)
            except metadata.PackageNotFoundError:
                sys.exit("the README installs shearjam[%s], but %s is not installed here"
                         % (extra, name))
    scripts = [e for e in dist.entry_points if e.group == "console_scripts"]
    if [e.name for e in scripts] != ["shearjam"]:
        sys.exit("the installed package has no `shearjam` command (console scripts: %s)"
                 % [e.name for e in scripts])
    found = shutil.which("shearjam")
    ours = Path(sysconfig.get_path("scripts")) / "shearjam"
    if found is None or Path(found).resolve() != ours.resolve():
        sys.exit("`shearjam` on PATH is %s, not the installed package's command %s "
                 "(activate the environment, or put its scripts folder first on PATH)"
                 % (found, ours))
    print("shearjam on PATH: %s (the package's command); extras: %s"
          % (found, ", ".join(install_extras(readme)) or "none"), flush=True)


def main():
    readme = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "README.md")
    code = blocks(readme.resolve())
    check_environment(readme.resolve())
    with tempfile.TemporaryDirectory(prefix="shearjam-readme-") as tmp:
        os.chdir(tmp)
        namespace = {"__name__": "__main__"}
        for i, block in enumerate(code, 1):
            print("# --- README block %d of %d" % (i, len(code)), flush=True)
            exec(compile(block, "%s (python block %d)" % (readme, i), "exec"), namespace)
    print("the README's Python example ran (%d blocks)" % len(code))


if __name__ == "__main__":
    main()
