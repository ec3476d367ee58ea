"""The `shearjam` command that the wheel installs (the console script of
`shearjam._cli`): the binary's command line run by the package's compiled
module. Each test runs it and target/release/shearjam side by side and
compares what they print, their exit codes and the files they write."""

import os
import signal
import subprocess

from conftest import wait_for_rows

RUN_FILES = ["config.toml", "summary.json", "timeseries.csv", "gx.csv", "final.xyz",
             "trajectory.gsd"]


def run(cmd, *args, **kw):
    return subprocess.run([str(cmd), *args], capture_output=True, text=True, **kw)


def test_the_wheel_installs_the_command_an_entry_point_not_a_binary(shearjam_cmd):
    head = shearjam_cmd.read_bytes()[:4096]
    # A console script: a few lines of Python that call shearjam._cli.main,
    # which runs the compiled module (no second build of the program).
    assert head.startswith(b"#!") and b"python" in head.split(b"\n", 1)[0], head[:200]
    assert b"shearjam._cli" in head, head


def test_version_and_help_are_the_binarys(shearjam_cmd, shearjam_bin):
    for args in (["--version"], ["--help"], ["run", "--help"], ["sweep", "status", "--help"]):
        ours, theirs = run(shearjam_cmd, *args), run(shearjam_bin, *args)
        assert ours.returncode == theirs.returncode == 0, (args, ours.stderr)
        assert ours.stdout == theirs.stdout, args
        assert ours.stderr == theirs.stderr == "", args
    assert run(shearjam_cmd, "--version").stdout.startswith("shearjam ")


def test_bad_input_gives_the_binarys_message_and_code(shearjam_cmd, shearjam_bin, tmp_path):
    cases = [
        ["run", "--out", "x", "--set", "sigma=-1"],   # the program's own check: 2
        ["run", "--out", "x", "--set", "bogus=1"],
        ["run"],                                        # clap's: 2
        ["frobnicate"],
        ["run", "--resume", "missing"],
        ["sweep", "status", "missing"],                 # a failure: 1 or 2, as the binary
    ]
    for args in cases:
        ours = run(shearjam_cmd, *args, cwd=tmp_path)
        theirs = run(shearjam_bin, *args, cwd=tmp_path)
        assert ours.returncode == theirs.returncode != 0, (args, ours.stderr, theirs.stderr)
        assert ours.stderr == theirs.stderr, args
        assert ours.stdout == theirs.stdout, args
    assert not (tmp_path / "x").exists()


def test_a_run_through_the_command_writes_the_binarys_files(shearjam_cmd, shearjam_bin, tmp_path):
    sets = ["--set", "n=32", "--set", "sigma=1e-3", "--set", "strain=0.03",
            "--set", "transient=0.01", "--set", "seed=3", "--set", "sample_every=4"]
    for name, cmd in (("ours", shearjam_cmd), ("theirs", shearjam_bin)):
        p = run(cmd, "run", "--quiet", "--out", str(tmp_path / name), *sets)
        assert p.returncode == 0, p.stderr
    for f in RUN_FILES:
        assert (tmp_path / "ours" / f).read_bytes() == (tmp_path / "theirs" / f).read_bytes(), f


def test_a_closed_pipe_ends_the_command_as_it_ends_the_binary(shearjam_cmd, shearjam_bin, tmp_path):
    (tmp_path / "sweep.toml").write_text("[run]\nn = 16\n[grid]\nrho = [0.8, 0.82]\n")
    results = []
    for name, cmd in (("ours", shearjam_cmd), ("theirs", shearjam_bin)):
        for args in (["--help"], ["sweep", "plan", "sweep.toml", "--out", name],
                     ["sweep", "status", name]):
            # A pipe whose reader is gone before the program writes: every
            # write to standard output fails (EPIPE; SIGPIPE is ignored).
            r, w = os.pipe()
            os.close(r)
            try:
                p = subprocess.run([str(cmd), *args], stdout=w, stderr=subprocess.PIPE,
                                   text=True, cwd=tmp_path)
            finally:
                os.close(w)
            results.append((args[0] if args[0] != "sweep" else args[1], p.returncode, p.stderr))
    half = len(results) // 2
    assert results[:half] == results[half:]
    assert all(code == 0 and err == "" for _, code, err in results), results
    assert (tmp_path / "ours" / "manifest.csv").read_bytes() == \
        (tmp_path / "theirs" / "manifest.csv").read_bytes()


def test_ctrl_c_in_the_command_checkpoints_and_exits_3_as_the_binary(shearjam_cmd, shearjam_bin,
                                                                      tmp_path):
    outcome = {}
    for name, cmd in (("ours", shearjam_cmd), ("theirs", shearjam_bin)):
        out = tmp_path / name
        p = subprocess.Popen([str(cmd), "run", "--out", str(out), "--allow-long",
                              "--set", "n=1024", "--set", "strain=200", "--set", "sample_every=10"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            # The run has installed its handlers before it writes anything.
            wait_for_rows(out / "timeseries.csv", p)
            p.send_signal(signal.SIGINT)
            stdout, stderr = p.communicate(timeout=120)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        assert (out / "checkpoint").is_file(), name
        assert not (out / "summary.json").exists(), name
        last = stderr.strip().splitlines()[-1] if stderr.strip() else ""
        outcome[name] = (p.returncode, stdout, last.replace(str(out), "OUT"))
    assert outcome["ours"][0] == 3, outcome
    assert outcome["ours"] == outcome["theirs"]
    assert "--resume OUT" in outcome["ours"][2], outcome


def test_sweep_slurm_scripts_run_the_command_not_the_interpreter(shearjam_cmd, shearjam_bin,
                                                                 tmp_path):
    (tmp_path / "sweep.toml").write_text("[run]\nn = 16\n[grid]\nrho = [0.8, 0.82]\n")
    assert run(shearjam_cmd, "sweep", "plan", "sweep.toml", "--out", "s", cwd=tmp_path).returncode == 0
    ours = run(shearjam_cmd, "sweep", "slurm", "s", cwd=tmp_path)
    theirs = run(shearjam_bin, "sweep", "slurm", "s", cwd=tmp_path)
    assert ours.returncode == theirs.returncode == 0, ours.stderr
    execs = [line for line in ours.stdout.splitlines() if line.startswith("exec ")]
    assert execs and all(line.startswith("exec '%s' sweep run " % os.path.realpath(shearjam_cmd))
                         for line in execs), execs
    bin_path = os.path.realpath(shearjam_bin)
    assert ours.stdout == theirs.stdout.replace(bin_path, os.path.realpath(shearjam_cmd))
