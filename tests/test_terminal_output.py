"""Progress in a log file: whole lines, nothing cut to ``…``; the rich bar on a terminal."""

from __future__ import annotations

import io

from rich.console import Console
from rich.progress import Progress

from jaxgen._io import LogProgress, progress


def test_a_pipe_gets_whole_lines_with_rate_and_eta() -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, width=80)  # not a terminal, 80 columns
    bar = progress(console=console, describe=lambda f: f"{f['sps']:,.0f} env-steps/s",
                   interval=0.0, unit=" chunks")  # fmt: skip
    assert isinstance(bar, LogProgress)
    with bar:
        task = bar.add_task("training", total=20, sps=0.0)
        for _ in range(20):
            bar.update(task, advance=1, sps=123456.0)
    lines = buffer.getvalue().splitlines()
    assert len(lines) == 20
    assert lines[2].startswith("training: 3/20 chunks (15%) | 123,456 env-steps/s | elapsed ")
    assert lines[-1].startswith("training: 20/20 chunks (100%)") and "eta 0:00:00" in lines[-1]
    assert all("…" not in line for line in lines)


def test_lines_are_rate_limited_but_the_last_is_always_printed() -> None:
    buffer = io.StringIO()
    with progress(console=Console(file=buffer), interval=3600.0) as bar:
        task = bar.add_task("pieces", total=5)
        for _ in range(5):
            bar.advance(task)
    lines = buffer.getvalue().splitlines()
    assert [line.split(" |")[0] for line in lines] == ["pieces: 1/5 (20%)", "pieces: 5/5 (100%)"]


def test_a_terminal_gets_the_rich_bar() -> None:
    console = Console(file=io.StringIO(), force_terminal=True)
    assert isinstance(progress(console=console), Progress)


def test_the_study_summary_fits_80_columns_for_five_agent_counts() -> None:
    from jaxgen.experiments import METHODS, quick_config, summary_key, summary_table

    class Result:  # the widest cells: "100.0±10.5"
        config = quick_config(num_agents=(1, 2, 3, 4, 5))

        def rows(self):
            return [
                {
                    "method": m,
                    "num_agents": n,
                    "budget": "T100",
                    "coverage_mean": 100.0,
                    "coverage_ci": [89.5, 100.0],
                }  # fmt: skip
                for m in METHODS[:-1]
                for n in self.config.num_agents
            ]

    buffer = io.StringIO()
    console = Console(file=buffer, width=80)
    console.print(summary_table(Result()))
    lines = buffer.getvalue().splitlines()
    assert max(len(line) for line in lines) <= 80
    body = [line for line in lines if "±" in line and not line.startswith("Table 1")]
    assert len(body) == len(METHODS) - 1  # one line per method: nothing wrapped
    assert all(line.count("100.0±10.5") == 5 for line in body)
    assert body[1].split()[:2] == ["rand", "wp"] and "…" not in buffer.getvalue()
    key = summary_key(Result())
    assert (
        "rand wp = random waypoints" in key
        and "GA+DDQN = GA+DDQN (paper) [grid, multiscale]" in key
    )
    ours = f"GA+DDQN+ = GA+DDQN+ (ours) [{Result.config.variant_observation}]"
    assert ours in key and "split = greedy split" in key
