"""Tasks shared between forked processes (runtime/forked.py): shares, order, failures, the paper CLI."""
import os
import signal
from pathlib import Path

import pytest

from symgran.runtime import forked
from symgran.runtime.forked import WorkerError, run_shared, split

needs_fork = pytest.mark.skipif(not forked.fork_is_safe(), reason="tasks are forked on Linux only; elsewhere they run one after another "
                                "(test_serial_without_fork_gives_the_same_results)")


def test_split_balances_the_cost_and_keeps_task_order():
    cost = {"a": 4.0, "b": 3.0, "c": 2.0, "d": 2.0, "e": 1.0}
    shares = split(list("abcde"), 2, cost)
    assert sorted(t for s in shares for t in s) == list("abcde")
    loads = [sum(cost[t] for t in s) for s in shares]
    assert max(loads) == 6.0                       # the best split of 12 into two
    assert all(s == sorted(s) for s in shares)
    assert split(list("abcde"), 1, cost) == [list("abcde")]
    assert len(split(list("ab"), 8, cost)) == 2    # no empty shares


def test_an_unmeasured_task_counts_as_the_most_expensive():
    shares = split(["big", "new", "tiny"], 2, {"big": 5.0, "tiny": 0.1})
    assert not any({"big", "new"} <= set(s) for s in shares)     # "new", counted as 5, does not join "big"


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True])
def test_jobs_must_be_a_positive_integer(jobs):
    with pytest.raises(ValueError, match=r"jobs = .*: must be an integer >= 1"):
        split(["a"], jobs, {})


def test_a_task_may_appear_once():
    with pytest.raises(ValueError, match="each task may appear once"):
        run_shared(["a", "a"], str, 2, {})


@needs_fork
def test_results_come_back_in_task_order_from_several_processes():
    tasks = [f"t{i}" for i in range(5)]
    out = run_shared(tasks, lambda t: [t, os.getpid()], 3, {t: 1.0 for t in tasks})
    assert [r[0] for r in out] == tasks
    pids = {r[1] for r in out}
    assert len(pids) == 3 and os.getpid() in pids
    assert run_shared(tasks, lambda t: [t, os.getpid()], 1, {})[0] == ["t0", os.getpid()]


@needs_fork
def test_a_failure_in_a_worker_names_the_task_and_keeps_the_others():
    def run(t):
        if t == "bad" and os.getpid() != parent:
            raise ArithmeticError("the bad task broke")
        return t.upper()
    parent = os.getpid()
    cost = {"good": 2.0, "bad": 1.0, "fine": 1.0}    # "bad" and "fine" go to the child
    with pytest.raises(WorkerError) as err:
        run_shared(["good", "bad", "fine"], run, 2, cost)
    assert "task bad failed in a worker process" in str(err.value)
    assert "ArithmeticError: the bad task broke" in str(err.value)        # the child's traceback
    assert err.value.results == ["GOOD", None, "FINE"]


@needs_fork
def test_a_worker_that_dies_is_named_with_how_it_died():
    def run(t):
        if t == "crash":
            os.kill(os.getpid(), signal.SIGKILL)
        return t
    with pytest.raises(WorkerError, match=r"(?s)task crash failed .*ended without a report: killed by signal 9"):
        run_shared(["main", "crash"], run, 2, {"main": 2.0, "crash": 1.0})


@needs_fork
def test_a_result_json_cannot_carry_is_reported():
    with pytest.raises(WorkerError, match=r"(?s)task b failed .*ended without a report: exit code 1"):
        run_shared(["a", "b"], lambda t: {1, 2} if t == "b" else t, 2, {"a": 2.0, "b": 1.0})


def test_serial_without_fork_gives_the_same_results(monkeypatch):
    monkeypatch.setattr(forked, "fork_is_safe", lambda: False)
    pids = run_shared(["a", "b", "c"], lambda t: os.getpid(), 3, {})
    assert pids == [os.getpid()] * 3


@needs_fork
def test_paper_cli_reports_every_figure_in_order_and_a_failure(monkeypatch, tmp_path, capsys):
    """`symgran paper all` on figures shared between two processes: the reports in figure order,
    exit code 1 for the failed one, the others written (made-up figures: only the sharing is tested)."""
    from symgran import cli
    from symgran.drivers import PathError
    from symgran.examples import paper

    def run_figure(fig, out, plots, model):
        if fig == "b":
            raise PathError("step 0 (b) failed after t = 0.5", partial=None)
        path = Path(out) / f"{fig}.csv"
        path.write_text(str(os.getpid()))
        return None, [path]

    monkeypatch.setattr(paper, "FIGURES", {"a": None, "b": None, "c": None})
    monkeypatch.setattr(paper, "FIGURE_SECONDS", {"a": (2.0, 0.0), "b": (1.0, 0.0), "c": (1.0, 0.0)})
    monkeypatch.setattr(paper, "run_figure", run_figure)
    assert cli.main(["paper", "all", "--no-plots", "--jobs", "2", "--out", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert out.splitlines() == [f"wrote {tmp_path / 'a.csv'}", f"wrote {tmp_path / 'c.csv'}"]
    assert "symgran paper: b failed: step 0 (b) failed after t = 0.5" in err
    assert (tmp_path / "a.csv").read_text() != (tmp_path / "c.csv").read_text()    # two processes


@needs_fork
def test_an_interrupt_of_the_parent_ends_every_worker(tmp_path):
    """SIGINT to `symgran paper all` left a worker running; now none outlives the interrupt."""
    import time
    pidfile = tmp_path / "child.pid"

    def run(task):
        if task == "a":                     # the parent's share: interrupted after the child started
            while not pidfile.exists():
                time.sleep(0.01)
            raise KeyboardInterrupt
        pidfile.write_text(str(os.getpid()))
        time.sleep(60)
        return task

    with pytest.raises(KeyboardInterrupt):
        run_shared(["a", "b"], run, 2, {"a": 2.0, "b": 1.0})
    pid = int(pidfile.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)                     # gone, and reaped
