"""The first hour of a new user: help that says each default once, and a `jaxgen train` that
Ctrl-C never crashes and that resumes to the same bits."""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from jaxgen.cli import build_parser
from jaxgen.cli.bench import bench_out_args

ROOT = Path(__file__).resolve().parents[1]


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


@pytest.mark.parametrize("name", sorted(_commands()))
def test_every_command_has_a_description_and_every_option_help(name: str) -> None:
    command = _commands()[name]
    assert command.description and len(command.description) > 40, name
    text = command.format_help()
    for action in command._actions:
        if action.help == argparse.SUPPRESS:
            continue
        assert action.help, f"{name} {action.option_strings or action.dest} has no help text"
    # one "(default: ...)" at most per option (the formatter used to add "(default: None)")
    for block in text.split("\n  -")[1:]:
        assert block.count("default") <= 1, block
    assert "(default: None)" not in text and "(default: False)" not in text


def test_bench_writes_into_the_folder_it_is_given(tmp_path: Path) -> None:
    assert bench_out_args("suite", tmp_path) == ["--out", str(tmp_path)]
    assert bench_out_args("env_throughput", tmp_path) == [
        "--out",
        str(tmp_path / "env_throughput.json"),
    ]


def test_jaxgen_bench_knows_every_bench_script():
    """Every script of bench/ is runnable as `jaxgen bench NAME`, except those that read
    another result (study_time), compare two commits (train_ab) or are a library
    (numpy_grid_env); every script of studies/ is
    named as a study (`python -m studies.NAME`), none as a benchmark."""
    from jaxgen.cli.bench import BENCHES, STUDIES

    def scripts(folder: str) -> set[str]:
        return {p.stem for p in (ROOT / folder).glob("[!_]*.py")}

    assert set(BENCHES) == scripts("bench") - {"study_time", "train_ab", "numpy_grid_env"}
    assert set(STUDIES) == scripts("studies")
    assert not set(BENCHES) & set(STUDIES)


def test_jaxgen_bench_names_a_study_and_its_command(capsys) -> None:
    from jaxgen.cli import main

    assert main(["bench", "dqn_variants"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "`python -m studies.dqn_variants`" in err, err


def test_jaxgen_bench_without_a_source_checkout_says_so_in_one_line(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    """Installed from a wheel (no bench/ beside the jaxgen package): exit 2, one line, no
    traceback, before any output folder is made."""
    from jaxgen.cli import bench as bench_cli
    from jaxgen.cli import main

    site = tmp_path / "site-packages"  # what parents[2] of jaxgen/cli/bench.py is for a wheel
    site.mkdir()
    monkeypatch.setattr(bench_cli, "source_root", lambda: site)
    out = tmp_path / "o"
    for argv in (["bench", "--out", str(out)], ["bench", "env_throughput", "--quick"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith("jaxgen: error: jaxgen bench runs the bench/ scripts of a source"
                              " checkout (git clone"), err  # fmt: skip
        assert err.rstrip().endswith(f"none found next to {site}"), err
    assert not out.exists()


# --------------------------------------------------------------------------- interruption

# B = 16 envs: warm-up 10,000 env steps + 6 chunks of 500 x 2 x 16 = 16,000; a checkpoint after
# every chunk (--checkpoint-every tiny), so every moment below has something to resume from, and
# enough chunks that no moment can fall into the last one (a run that is told to stop in its
# last chunk simply finishes).
TRAIN = ["train", "--num-envs", "16", "--train-steps", "106000", "--no-progress"]
CHUNKS = 6


class _Run:
    """``python -m jaxgen ARGS`` in the background; its stdout lines are collected as they come
    (``lines``), its stderr goes to a file (read once it ended)."""

    def __init__(self, args: list[str], stderr: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self._stderr_path = stderr
        self._stderr = stderr.open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jaxgen", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def said(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    def wait_for(self, predicate, timeout: float = 240.0) -> None:
        """Polls ``predicate`` until it holds; fails if the run ends first."""
        deadline = time.monotonic() + timeout
        while not predicate():
            assert self.proc.poll() is None, "the run ended before the moment to interrupt it"
            assert time.monotonic() < deadline, "timed out waiting for the moment to interrupt"
            time.sleep(0.05)

    def finish(self, timeout: float = 600.0) -> tuple[int, str, str]:
        """(exit code, stdout, stderr) once the run ended."""
        code = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=60)
        self._stderr.close()
        return code, "".join(self.lines), self._stderr_path.read_text()


# Printed by `jaxgen train` once its SIGINT/SIGTERM handlers are installed (after the imports):
# a signal before then meets the interpreter's default handlers, whatever jaxgen does.
STARTED = "(Ctrl-C: save at the next chunk boundary and stop)"


def _resume_command(stderr: str) -> list[str]:
    line = [ln for ln in stderr.splitlines() if "resume with: jaxgen " in ln][-1]
    return shlex.split(line.split("resume with: jaxgen ", 1)[1])


@pytest.mark.slow
def test_interrupted_train_resumes_to_the_same_policy_bytes(tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    code, _, err = _Run([*TRAIN, "--out", str(reference)], tmp_path / "reference.err").finish()
    assert code == 0, err

    out = tmp_path / "run"
    ckpt = out / "checkpoints"

    def saved() -> int:
        return max((int(p.name) for p in ckpt.iterdir() if p.name.isdigit()), default=-1)

    # Each moment: (what to wait for, the signal); each resumed run is interrupted again.
    # 1. 2 s after the run said it started: preparing the folder / compiling, before any chunk
    #    (this used to segfault, exit -11); the run saves where it is (chunk 0 = after the
    #    warm-up, or the chunk it was in) and exits 130.
    # 2. once the resumed run has written a new checkpoint: it is in its next chunk, which it ends
    #    and saves before it stops.
    # 3. SIGTERM as soon as the next resume said it started: restoring / compiling.
    # (Waiting for STARTED, not for a fixed time since launch: on a loaded CI machine the imports
    # alone once took over 3 s, and SIGTERM then met the default handler, exit -15.)
    def after_start(run: _Run, seconds: float):
        seen: list[float] = []

        def moment() -> bool:
            if not seen and run.said(STARTED):
                seen.append(time.monotonic())
            return bool(seen) and time.monotonic() - seen[0] >= seconds

        return moment

    moments = [
        (lambda run, last: after_start(run, 2.0), signal.SIGINT),
        (lambda run, last: lambda: saved() > last, signal.SIGINT),
        (lambda run, last: after_start(run, 0.0), signal.SIGTERM),
    ]
    args = [*TRAIN, "--checkpoint-every", "0.001", "--out", str(out)]
    last = -1
    for i, (when, signum) in enumerate(moments):
        run = _Run(args, tmp_path / f"moment{i}.err")
        run.wait_for(when(run, last))
        run.proc.send_signal(signum)
        code, _, err = run.finish()
        assert code == 130, (code, err)
        assert "interrupted at" in err and "Traceback" not in err, err
        args = _resume_command(err)
        assert args[-1] == "--resume" and "--out" in args
        assert saved() >= max(last, 0)  # a checkpoint exists and progress never goes back
        last = saved()
    code, shown, err = _Run(args, tmp_path / "last.err").finish()
    assert code == 0, err
    steps = 10_000 + last * 16_000
    assert f"resuming from {steps:,} env steps per seed (chunk {last} of {CHUNKS})" in shown
    assert STARTED in shown

    assert (out / "policy-seed0.msgpack").read_bytes() == (
        reference / "policy-seed0.msgpack"
    ).read_bytes()
    assert not ckpt.exists()  # deleted once the run completed
