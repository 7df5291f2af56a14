"""Monte Carlo on a Dask distributed cluster (issue 14): `evaluate --scheduler` and
`campaign --scheduler` on a `distributed.LocalCluster` of two worker processes give the
results of `--jobs 1`; a scheduler that cannot be reached, a malformed address and workers
without the package each end in one clear line.

The cluster listens on 127.0.0.1 only (TCP, no DDS: these tools start no ROS node)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from distributed import Client, LocalCluster

from skewed_imu_fdi.tools import campaign, evaluate, montecarlo

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    """Two worker processes, one thread each, on the loopback interface; the workers find
    the package through PYTHONPATH, as workers started by hand would find it installed."""
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), before) if p)
    try:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address="127.0.0.1:0") as cl:
            yield cl
    finally:
        if before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = before


def test_evaluate_on_the_cluster_writes_the_results_json_of_one_process(
    cluster: LocalCluster, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--experiments", "d,e,f", "--runs", "3", "--seed", "2", "--no-figures",
              "--sequential-false-alarm", "1e-3", "--arl0-cap", "2"]
    assert evaluate.main([*common, "--out", str(tmp_path / "one"), "--jobs", "1", "-q"]) == 0
    assert evaluate.main([*common, "--out", str(tmp_path / "dask"), "--scheduler",
                          cluster.scheduler_address]) == 0
    err = capsys.readouterr()
    assert f"on the Dask cluster at {cluster.scheduler_address} (2 workers)" in err.out
    assert "evaluate: 100%" in err.err  # the progress bar counts the cluster's runs
    one = (tmp_path / "one" / "results.json").read_bytes()
    assert (tmp_path / "dask" / "results.json").read_bytes() == one
    assert {"d", "e", "f", "f_cone5"} <= set(json.loads(one))


def test_campaign_work_on_the_cluster_is_the_work_of_one_process(cluster: LocalCluster
                                                                  ) -> None:
    """A slice of the quick campaign (cases on every geometry, a sequence): the same cases
    and outcomes from the cluster's workers, in the same order, as from this process."""
    tasks, seqs = campaign.plan(quick=True, detector="glr")
    work = [("case", t) for t in tasks[::40]] + [("seq", seqs[0])]
    with Client(cluster) as client:
        remote = montecarlo.run_pool(campaign._work, work, 1, desc="t", unit="case",
                                     progress=False, scheduler=client)
    assert remote == montecarlo.run_pool(campaign._work, work, 1, desc="t", unit="case",
                                         progress=False)


def test_a_scheduler_that_cannot_be_reached_is_one_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(montecarlo, "CONNECT_TIMEOUT_S", 1.0)
    for prog, argv in (
        (evaluate, ["--experiments", "d", "--runs", "1", "--out", str(tmp_path), "-q"]),
        (campaign, ["--quick", "--no-progress"]),
    ):
        with pytest.raises(SystemExit) as exc:
            prog.main([*argv, "--scheduler", "tcp://127.0.0.1:9"])
        assert exc.value.code == 1
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"{prog.PROG}: error: cannot reach the Dask scheduler at "
                              "tcp://127.0.0.1:9") and "\n" not in err
    assert not (tmp_path / "results.json").exists()


@pytest.mark.parametrize("address", ["localhost", "tcp://host", "tcp://h:80x", "8786", ""])
def test_a_malformed_scheduler_address_is_refused_before_connecting(
    address: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--experiments", "d", "--runs", "1", "--out", str(tmp_path), "-q",
                       "--scheduler", address])
    err = capsys.readouterr().err
    assert exc.value.code == 1  # empty too (an unset shell variable): not the local pool
    assert "is not an address like tcp://HOST:PORT" in err


def test_workers_without_the_package_say_so(cluster: LocalCluster, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A function of a module the workers cannot import (the package not installed where
    they run): SchedulerError naming the module, not a worker traceback."""
    mod = tmp_path / "only_here_skewed.py"
    mod.write_text("def double(x):\n    return 2 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import only_here_skewed  # noqa: PLC0415 - the module exists only for this test

    with Client(cluster) as client, pytest.raises(montecarlo.SchedulerError) as exc:
        montecarlo.run_pool(only_here_skewed.double, [1, 2], 1, desc="t", unit="x",
                            progress=False, scheduler=client)
    assert "a Dask worker cannot import 'only_here_skewed'" in str(exc.value)
    sys.modules.pop("only_here_skewed", None)


def test_a_scheduler_without_workers_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    """A scheduler started, its workers not (yet): an error after the wait, not a hang."""
    monkeypatch.setattr(montecarlo, "CONNECT_TIMEOUT_S", 1.0)
    with LocalCluster(n_workers=0, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as empty, \
            pytest.raises(montecarlo.SchedulerError) as exc:
        montecarlo.run_pool(campaign._work, [], 1, desc="t", unit="x", progress=False,
                            scheduler=empty.scheduler_address)
    assert "no Dask worker joined the scheduler within 1 s" in str(exc.value)
