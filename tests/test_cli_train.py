"""The first hour of a new user: help that says each default once, and a `jaxgen train` that
Ctrl-C never crashes and that resumes to the same bits."""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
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
    assert bench_out_args("heldout_baselines", tmp_path) == [
        "--out",
        str(tmp_path / "heldout_baselines"),
    ]


# --------------------------------------------------------------------------- interruption

# B = 16 envs: warm-up 10,000 env steps + 6 chunks of 500 x 2 x 16 = 16,000; a checkpoint after
# every chunk (--checkpoint-every tiny), so every moment below has something to resume from, and
# enough chunks that no moment can fall into the last one (a run that is told to stop in its
# last chunk simply finishes).
TRAIN = ["train", "--num-envs", "16", "--train-steps", "106000", "--no-progress"]
CHUNKS = 6


def _jaxgen(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "jaxgen", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 240.0) -> None:
    """Polls ``predicate`` until it holds; fails if the run ends first."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, "the run ended before the moment to interrupt it"
        assert time.monotonic() < deadline, "timed out waiting for the moment to interrupt"
        time.sleep(0.05)


def _resume_command(stderr: str) -> list[str]:
    line = [ln for ln in stderr.splitlines() if "resume with: jaxgen " in ln][-1]
    return shlex.split(line.split("resume with: jaxgen ", 1)[1])


@pytest.mark.slow
def test_interrupted_train_resumes_to_the_same_policy_bytes(tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    proc = _jaxgen([*TRAIN, "--out", str(reference)])
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err

    out = tmp_path / "run"
    ckpt = out / "checkpoints"

    def saved() -> int:
        return max((int(p.name) for p in ckpt.iterdir() if p.name.isdigit()), default=-1)

    # Each moment: (what to wait for, the signal); each resumed run is interrupted again.
    # 1. 3 s in: start-up / compilation, before any chunk (this used to segfault, exit -11);
    #    the run saves where it is (chunk 0 = after the warm-up, or the chunk it was in) and exits 130.
    # 2. once the resumed run has written a new checkpoint: it is in its next chunk, which it ends
    #    and saves before it stops.
    # 3. SIGTERM 3 s into the next resume: restoring / compiling (or its first chunk).
    moments = [
        (lambda t0, last: time.monotonic() - t0 > 3.0, signal.SIGINT),
        (lambda t0, last: saved() > last, signal.SIGINT),
        (lambda t0, last: time.monotonic() - t0 > 3.0, signal.SIGTERM),
    ]
    args = [*TRAIN, "--checkpoint-every", "0.001", "--out", str(out)]
    last = -1
    for when, signum in moments:
        started = time.monotonic()
        proc = _jaxgen(args)
        _wait_for(lambda when=when, started=started, last=last: when(started, last), proc)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 130, (proc.returncode, err)
        assert "interrupted at" in err and "Traceback" not in err, err
        args = _resume_command(err)
        assert args[-1] == "--resume" and "--out" in args
        assert saved() >= max(last, 0)  # a checkpoint exists and progress never goes back
        last = saved()
    proc = _jaxgen(args)
    shown, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    steps = 10_000 + last * 16_000
    assert f"resuming from {steps:,} env steps per seed (chunk {last} of {CHUNKS})" in shown

    assert (out / "policy-seed0.msgpack").read_bytes() == (
        reference / "policy-seed0.msgpack"
    ).read_bytes()
    assert not ckpt.exists()  # deleted once the run completed
