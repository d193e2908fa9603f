"""Campaigns (issue #14): the campaign file, run identity, Dask execution with faults, resume, table, report.

The Dask tests share one local cluster of 2 single-threaded worker processes
(module fixture) and 1 s runs of ``increasing-speed``; about a minute on an
idle 2-core machine with a warm solver cache.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pnmpc.campaign import TEST_FAULTS_ENV, RunStatus, load_campaign, parse_campaign, run_id_of
from pnmpc.errors import CampaignError

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")


@pytest.fixture(autouse=True)
def _test_faults_allowed(monkeypatch):
    """The campaign files of these tests may hold the test-only ``test_faults`` key."""
    monkeypatch.setenv(TEST_FAULTS_ENV, "1")


# 2 speeds x 2 perception modes x 3 seeds = 12 runs; one raises, one kills its worker (twice: it is
# retried once), one reports a divergence.
SMALL = """\
name: small
scenario: increasing-speed
duration_s: 1.0
grid:
  features.0.speed_end_mps: [1.0, 2.5]
  controller.perception: [true, false]
seeds: [0, 1, 2]
test_faults:
  - {seed: 1, fault: raise, where: {features.0.speed_end_mps: 2.5, controller.perception: true}}
  - {seed: 2, fault: segfault, where: {features.0.speed_end_mps: 1.0, controller.perception: false}}
  - {seed: 2, fault: diverge, where: {features.0.speed_end_mps: 2.5, controller.perception: false}}
"""
# The table's metrics that a run must reproduce bit for bit in-process (solve times excluded: wall clock).
DETERMINISTIC = (
    "min_c_beta",
    "time_out_of_view_s",
    "tracking_rms_x_m",
    "tracking_rms_3d_m",
    "torque_command_outside_steps",
    "marker_peak_speed_mps",
    "tilt_max_deg",
)


def _write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- the file


BASE = "name: t\nscenario: increasing-speed\nduration_s: 1.0\n"


@pytest.mark.parametrize(
    "body, key",
    [
        ("grid: {camera.latency: [0.01]}\n", "grid.camera.latency"),  # unknown scenario key
        ("grid: {camera.latency_s: [0.01, -1.0]}\n", "grid.camera.latency_s[1]"),  # out of range
        ("grid: {features.3.speed_end_mps: [1.0]}\n", "grid.features.3.speed_end_mps"),  # no such feature
        ("grid: {features.0.speed_end_mps: 2.0}\n", "grid.features.0.speed_end_mps"),  # not a list
        ("grid: {perturbations.thrust_coefficient: [-0.95]}\n", "grid.perturbations.thrust_coefficient[0]"),
        ("grid: {perturbations.wingspan: [0.1]}\n", "grid.perturbations.wingspan"),
        ("grid: {perturbations.mass: [-0.95]}\n", "grid.perturbations.mass[0]"),  # mass_scale 0.05 < 0.1
        ("grid: {controller.perception: [maybe]}\n", "grid.controller.perception[0]"),
        ("random: {samples: 3, ranges: {camera.latency_s: [0.03, 0.0]}}\n", "random.ranges.camera.latency_s"),
        ("random: {samples: 0, ranges: {camera.latency_s: [0, 0.03]}}\n", "random.samples"),
        ("seeds: [0, -1]\n", "seeds[1]"),
        ("seeds: [1, 1]\n", "seeds"),
        ("colour: red\n", "colour"),
        ("test_faults: [{seed: 0, fault: explode}]\n", "test_faults[0].fault"),
    ],
)
def test_bad_campaign_file_is_one_line_naming_file_and_key(tmp_path, body, key):
    path = _write(tmp_path, BASE + body)
    with pytest.raises(CampaignError) as err:
        load_campaign(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: key '{key}"), msg  # a grid value's error adds its index


def test_bad_base_scenario_and_duration(tmp_path):
    with pytest.raises(CampaignError, match=r"c\.yaml: key 'scenario': no such scenario file"):
        load_campaign(_write(tmp_path, "name: t\nscenario: nowhere.yaml\n"))
    with pytest.raises(CampaignError, match=r"c\.yaml: key 'duration_s': .*must be"):
        load_campaign(_write(tmp_path, "name: t\nscenario: increasing-speed\nduration_s: -1\n"))
    with pytest.raises(CampaignError, match="no such campaign file, and not a built-in campaign"):
        load_campaign(tmp_path / "missing.yaml")


def test_expansion_overrides_and_perturbations():
    spec = parse_campaign(
        BASE + "grid:\n  features.0.speed_end_mps: [1.0, 2.0]\n  perturbations.mass: [-0.2, 0.1]\n"
        "random: {samples: 3, seed: 7, ranges: {camera.latency_s: [0.0, 0.03]}}\nseeds: [0, 4]\n",
        source="c.yaml",
    )
    assert len(spec.runs) == 2 * 2 * 3 * 2
    assert spec.axis_keys == ("features.0.speed_end_mps", "perturbations.mass", "camera.latency_s")
    from pnmpc import Platform

    nominal = Platform.preset("quad_x")
    for run in spec.runs:
        sc = run.scenario()
        assert run.scenario_data["features"][0]["speed_end_mps"] == run.axes["features.0.speed_end_mps"]
        # Plant only: the plant's mass scale moves, the controller's platform stays nominal.
        assert sc.plant.disturbances.mass_scale == pytest.approx(1.0 + run.axes["perturbations.mass"], abs=1e-15)
        assert sc.platform.mass == nominal.mass and sc.platform.inertia.tolist() == nominal.inertia.tolist()
        assert 0.0 <= sc.camera.latency_s <= 0.03
        assert sc.seed == run.seed and sc.duration_s == 1.0
    # Seeded: the same file draws the same samples.
    again = parse_campaign(BASE + "random: {samples: 3, seed: 7, ranges: {camera.latency_s: [0.0, 0.03]}}\n")
    lat = sorted({r.axes["camera.latency_s"] for r in spec.runs})
    assert sorted({r.axes["camera.latency_s"] for r in again.runs}) == lat and len(lat) == 3


def test_run_ids_follow_the_resolved_scenario():
    a = parse_campaign(BASE + "grid: {features.0.speed_end_mps: [1.0, 2.0, 3.0]}\nseeds: [0, 1]\n")
    b = parse_campaign(BASE + "grid: {features.0.speed_end_mps: [1, 2.0, 3.5]}\nseeds: [0, 1]\n")
    ids_a = {(r.axes["features.0.speed_end_mps"], r.seed): r.run_id for r in a.runs}
    ids_b = {(r.axes["features.0.speed_end_mps"], r.seed): r.run_id for r in b.runs}
    # 1 and 1.0 are the same run; a changed value changes exactly its runs.
    assert ids_b[(1, 0)] == ids_a[(1.0, 0)] and ids_b[(2.0, 1)] == ids_a[(2.0, 1)]
    assert not set(ids_a.values()) & {ids_b[(3.5, 0)], ids_b[(3.5, 1)]}
    assert len(set(ids_a.values())) == 6
    run = a.runs[0]
    assert run_id_of(run.scenario_data, None) == run.run_id
    assert run_id_of(run.scenario_data, None, "raise") != run.run_id


def test_numbers_are_hashed_by_value_and_exactly():
    from pnmpc.campaign.identity import canonical_json

    # Two integers beyond 2**53 (one float apart from each other) are two runs.
    assert canonical_json({"seed": 2**63 - 1}) != canonical_json({"seed": 2**63 - 2})
    assert canonical_json({"x": 2**53 + 1}) != canonical_json({"x": 2**53})
    # 2 and 2.0 are one run, also beyond 2**53; up to 2**53 written as before (the ids of earlier campaigns).
    assert canonical_json({"x": 2}) == canonical_json({"x": 2.0}) == '{"x":2.0}'
    assert canonical_json({"x": 2**60}) == canonical_json({"x": 2.0**60}) == '{"x":1152921504606846976}'
    assert canonical_json({"x": [0.1, -3, 1e-05]}) == '{"x":[0.1,-3.0,1e-05]}'
    spec = parse_campaign(BASE + f"seeds: [{2**63 - 2}, {2**63 - 1}]\n")  # refused as one run before
    assert len({r.run_id for r in spec.runs}) == 2


def test_test_faults_need_the_test_switch(tmp_path, monkeypatch):
    monkeypatch.delenv(TEST_FAULTS_ENV)
    path = _write(tmp_path, BASE + "test_faults: [{seed: 0, fault: raise}]\n")
    with pytest.raises(CampaignError) as err:
        load_campaign(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: key 'test_faults'") and TEST_FAULTS_ENV in msg and "\n" not in msg
    monkeypatch.setenv(TEST_FAULTS_ENV, "1")
    assert load_campaign(path).runs[0].fault.value == "raise"


def test_run_status_is_an_enum_of_the_conventions_strings():
    import enum

    assert issubclass(RunStatus, enum.Enum)
    assert [s.value for s in RunStatus] == ["completed", "diverged", "failed"]


def test_builtin_robustness_campaign():
    spec = load_campaign("robustness")
    assert 300 <= len(spec.runs) <= 1000
    speeds = {r.axes["features.0.speed_end_mps"] for r in spec.runs}
    assert min(speeds) == 1.0 and max(speeds) == 4.0
    assert {r.axes["controller.perception"] for r in spec.runs} == {True, False}
    assert {r.seed for r in spec.runs} == {0, 1, 2, 3, 4}
    for key, half in (("perturbations.mass", 0.2), ("perturbations.inertia", 0.2)):
        assert all(abs(r.axes[key]) <= half for r in spec.runs)
    assert all(0.0 <= r.axes["camera.latency_s"] <= 0.03 for r in spec.runs)


# --------------------------------------------------------------------------- on Dask


@pytest.fixture(scope="module")
def client():
    from pnmpc.campaign import local_client

    with local_client(2) as c:
        yield c


class _Stop(Exception):
    pass


# One xdist worker runs every test of the shared cluster (make test: -n 2 --dist loadgroup).
DASK = pytest.mark.xdist_group("campaign-dask")


@DASK
def test_campaign_on_two_workers_faults_interrupt_resume_and_table(client, tmp_path):
    from pnmpc.campaign import read_table, run_campaign
    from pnmpc.sim import simulate

    spec = parse_campaign(SMALL, source="small.yaml")
    assert len(spec.runs) == 12
    out = tmp_path / "camp"
    seen = []

    def stop_after_five(run, record):
        seen.append(run.run_id)
        if len(seen) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, out, client=client, progress=False, on_result=stop_after_five, echo=lambda m: None)
    first = {r["run_id"] for r in read_table(out)}
    assert first == set(seen) and len(first) == 5  # every finished run kept, and only those

    with pytest.raises(CampaignError, match="holds a campaign already"):
        run_campaign(spec, out, client=client, progress=False, echo=lambda m: None)
    outcome = run_campaign(spec, out, client=client, resume=True, progress=False, echo=lambda m: None)
    assert outcome.skipped == 5 and set(outcome.executed) == {r.run_id for r in spec.runs} - first

    rows = {r["run_id"]: r for r in read_table(out)}
    assert len(rows) == 12
    csv_header = (out / "campaign.csv").read_text().splitlines()[0].split(",")
    for col in (
        "run_id",
        "features.0.speed_end_mps",
        "controller.perception",
        "seed",
        "status",
        "error",
        "min_c_beta",
        "time_out_of_view_s",
        "tracking_rms_x_m",
        "torque_command_outside_steps",
        "solve_ms_median",
        "solve_ms_p99",
    ):
        assert col in csv_header
    faults = {r.run_id: r.fault.value for r in spec.runs if r.fault is not None}
    for run_id, fault in faults.items():
        row = rows[run_id]
        if fault == "raise":
            assert row["status"] == "failed" and "fault injected on purpose" in row["error"]
        elif fault == "diverge":
            assert row["status"] == "diverged" and "fault injected" in row["error"]
        else:  # killed its worker: retried once on a fresh worker, then recorded as final
            assert row["status"] == "failed" and "KilledWorker" in row["error"] and row["attempts"] == 2
            assert "died 2 time(s)" in row["error"]
    assert {r["status"] for r in rows.values()} == {s.value for s in RunStatus}  # the table holds the strings
    good = [r for r in spec.runs if r.fault is None]
    assert all(rows[r.run_id]["status"] == "completed" for r in good)
    assert all((out / "runs" / r.run_id / "summary.json").is_file() for r in spec.runs)
    assert not any((out / "runs" / r.run_id / "log.csv").exists() for r in spec.runs)  # logs only on request

    # The same runs one by one in-process (each scenario parsed from scratch) give the same metrics, bit for bit.
    from pnmpc.sim import Scenario

    for run in good:
        s = simulate(Scenario.from_dict(run.scenario_data), None, seed=run.seed, progress=False, plots=False).summary
        for col in DETERMINISTIC:
            assert rows[run.run_id][col] == s[col], (run.axes, run.seed, col)
        assert rows[run.run_id]["solve_ms_median"] > 0.0

    # A resume with one axis value changed runs only the runs that changed.
    changed = parse_campaign(SMALL.replace("[1.0, 2.5]", "[1.0, 2.0]"), source="small.yaml")
    outcome = run_campaign(changed, out, client=client, resume=True, progress=False, warm=False, echo=lambda m: None)
    moved = {r.run_id for r in changed.runs if r.axes["features.0.speed_end_mps"] == 2.0}
    # The run that killed its worker on both tries is final: --resume does not kill workers with it again.
    assert set(outcome.executed) == moved
    assert len(read_table(out)) == 12


@DASK
def test_a_run_cancelled_on_the_cluster_is_recorded_and_the_campaign_goes_on(client, tmp_path):
    from distributed import Future

    from pnmpc.campaign import read_table, run_campaign

    spec = parse_campaign(BASE + "seeds: [0, 1, 2, 3]\n", source="c.yaml")
    target = spec.runs[-1].run_id  # submitted last: not finished when the first result arrives
    seen = []

    def cancel_last(run, record):
        seen.append(run.run_id)
        if len(seen) == 1:
            client.cancel([Future(k, client) for k in list(client.futures) if str(k).startswith(f"run-{target}")])

    outcome = run_campaign(
        spec, tmp_path, client=client, progress=False, warm=False, on_result=cancel_last, echo=lambda m: None
    )
    rows = {r["run_id"]: r for r in read_table(tmp_path)}
    assert len(rows) == 4 and len(outcome.executed) == 4
    assert rows[target]["status"] == "failed" and "cancelled on the cluster" in rows[target]["error"]
    assert all(rows[r.run_id]["status"] == "completed" for r in spec.runs[:-1])
    # Not the run's own doing: --resume runs it again.
    again = run_campaign(spec, tmp_path, client=client, resume=True, progress=False, warm=False, echo=lambda m: None)
    assert again.executed == [target] and read_table(tmp_path)[-1]["status"] == "completed"


def _has_loaded_the_controller() -> bool:
    import sys

    return "pnmpc.controller" in sys.modules and "pnmpc.sim.simulate" in sys.modules


@DASK
def test_the_warm_up_reaches_every_worker_and_the_cluster_is_quiet(client, tmp_path):
    """One problem, two workers: both import and load it before the runs (a cold one paid ~0.45 s).

    The local cluster's periodic work is slowed (runner.QUIET_LOCAL_CLUSTER): read off the
    scheduler's and the workers' own timers, not the configuration.
    """
    from pnmpc.campaign.runner import _warm

    client.restart()  # fresh worker processes: nothing imported
    assert not any(client.run(_has_loaded_the_controller).values())
    spec = parse_campaign(BASE + "seeds: [0, 1, 2, 3]\n", source="c.yaml")
    said = []
    _warm(client, list(spec.runs), said.append)
    loaded = client.run(_has_loaded_the_controller)
    assert len(loaded) == 2 and all(loaded.values()), loaded
    assert "1 distinct problem(s) ready on 2 worker(s)" in said[0]

    def worker_timers(dask_worker):
        return dask_worker._tick_interval, "profile" in dask_worker.periodic_callbacks

    assert all(v == (0.2, False) for v in client.run(worker_timers).values())
    assert client.run_on_scheduler(lambda dask_scheduler: dask_scheduler._tick_interval) == 0.2
    nannies = client.cluster.workers.values()
    assert all(n.memory_manager.memory_monitor_interval == 1.0 for n in nannies)


class _FakeFuture:
    def result(self):
        return {}


class _FakeClient:
    """Seven workers, of which scheduler_info lists five unless asked for all (distributed 2025.4-2026.x)."""

    def __init__(self):
        self.addresses = [f"tcp://w{i}:1" for i in range(7)]
        self.targets = []

    def scheduler_info(self, n_workers=5):
        shown = self.addresses if n_workers == -1 else self.addresses[:n_workers]
        return {"workers": {a: {} for a in shown}}

    def submit(self, fn, run, *, workers=None, **kwargs):
        self.targets.append(workers)
        return _FakeFuture()


def test_the_warm_up_spreads_over_every_listed_worker():
    from pnmpc.campaign.runner import _warm

    fake = _FakeClient()
    spec = parse_campaign(BASE + "grid: {controller.perception: [true, false]}\n", source="c.yaml")
    said = []
    _warm(fake, list(spec.runs), said.append)
    # two problems on the first two workers, the first problem's step on each of the other five
    assert sorted(w[0] for w in fake.targets) == sorted(fake.addresses) and len(fake.targets) == 7
    assert "2 distinct problem(s) ready on 7 worker(s)" in said[0]
    empty = _FakeClient()
    empty.addresses = []
    _warm(empty, list(spec.runs), said.append)
    assert empty.targets == [None, None] and "no worker when the warm-up began" in said[1]


def test_quiet_settings_leave_what_the_user_configured():
    """A key the user's Dask configuration sets to another value than Dask ships is left alone."""
    import dask

    from pnmpc.campaign.runner import QUIET_LOCAL_CLUSTER, _shipped_default, _unless_user_set

    shipped = {k: _shipped_default(k) for k in QUIET_LOCAL_CLUSTER}
    assert shipped["distributed.admin.tick.interval"] == "20ms"  # distributed's own file
    with dask.config.set(shipped):  # as a user who configured nothing (an open local cluster sets them)
        assert _unless_user_set(QUIET_LOCAL_CLUSTER) == QUIET_LOCAL_CLUSTER
    with dask.config.set({**shipped, "distributed.admin.tick.interval": "50ms"}):
        kept = _unless_user_set(QUIET_LOCAL_CLUSTER)
    assert "distributed.admin.tick.interval" not in kept and len(kept) == len(QUIET_LOCAL_CLUSTER) - 1


@DASK
def test_a_scheduler_that_retries_crashes_itself_is_not_retried_on_top(tmp_path):
    import dask
    from distributed import Client, LocalCluster

    from pnmpc.campaign import read_table, run_campaign

    spec = parse_campaign(BASE + "test_faults: [{seed: 0, fault: segfault}]\n", source="c.yaml")
    said = []
    # An external scheduler's setting: it runs a task whose worker died up to 2 more times by itself.
    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 2, "distributed.scheduler.worker-saturation": 1.0}),
        LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
        Client(cluster) as c,
    ):
        run_campaign(spec, tmp_path, client=c, progress=False, warm=False, echo=said.append)
    (row,) = read_table(tmp_path)
    # 3 deaths, all the scheduler's: no resubmission (that would make 6).
    assert row["status"] == "failed" and row["attempts"] == 3 and "died 3 time(s)" in row["error"]
    assert any("allowed-failures is 2" in m and "tried 3 times" in m for m in said)


def test_multi_threaded_workers_are_refused(tmp_path):
    from distributed import Client, LocalCluster

    from pnmpc.campaign import run_campaign

    spec = parse_campaign(BASE, source="c.yaml")
    with (
        LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as cluster,
        Client(cluster) as two_threads,
    ):
        with pytest.raises(CampaignError) as err:
            run_campaign(spec, tmp_path, client=two_threads, progress=False, echo=lambda m: None)
    msg = str(err.value)
    assert "has 2 threads" in msg and "--nthreads 1" in msg and "\n" not in msg
    assert not (tmp_path / "runs").exists()  # nothing ran


@pytest.mark.parametrize("workers", [-1, 1.5, True, "2"])
def test_a_bad_worker_count_is_refused_before_anything_starts_or_is_written(workers, tmp_path):
    from pnmpc.campaign import local_client, run_campaign

    refused = r"workers must be an integer >= 0 \(0 or None: one per core\)"
    with pytest.raises(CampaignError, match=refused):
        with local_client(workers):
            pass
    spec = parse_campaign(BASE, source="c.yaml")
    with pytest.raises(CampaignError, match=refused):
        run_campaign(spec, tmp_path / "out", workers=workers, progress=False, echo=lambda m: None)
    assert not (tmp_path / "out").exists()  # a retry with a good count needs no --resume


def test_a_numpy_integer_is_a_worker_count():
    import numpy as np

    from pnmpc.campaign.runner import _checked_workers

    assert _checked_workers(np.int64(2)) == 2 and type(_checked_workers(np.int64(2))) is int
    assert _checked_workers(None) is None and _checked_workers(0) == 0


@DASK
def test_report_draws_every_axis(client, tmp_path):
    from pnmpc.campaign import run_campaign
    from pnmpc.campaign.report import write_report

    spec = parse_campaign(
        BASE + "grid:\n  controller.perception: [true, false]\n"
        "random: {samples: 2, seed: 1, ranges: {camera.latency_s: [0.0, 0.03]}}\n",
        source="r.yaml",
    )
    run_campaign(spec, tmp_path, client=client, progress=False, echo=lambda m: None)
    written = write_report(tmp_path)
    assert (tmp_path / "report-camera.latency_s.png") in written
    text = (tmp_path / "report.md").read_text()
    assert "with perception" in text and "without perception" in text
    import matplotlib.image

    image = matplotlib.image.imread(tmp_path / "report-camera.latency_s.png")
    assert image.ndim == 3 and image.shape[0] >= 200 and image.shape[1] >= 300  # a figure, not an empty file
    assert image[..., :3].std() > 0.05  # something drawn on the white page


def test_cli_campaign_errors(tmp_path, capsys):
    from pnmpc.cli import main

    bad = _write(tmp_path, BASE + "grid: {camera.latency: [0.01]}\n")
    assert main(["campaign", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pnmpc: error: ") and "camera.latency" in err and str(bad) in err and "\n" not in err
    assert main(["campaign", "report", str(tmp_path / "none")]) == 2
    assert "no campaign.parquet" in capsys.readouterr().err


def test_report_counts_the_runs_that_lost_the_vehicle(tmp_path):
    """The report's table and first panel give the diverged fraction apart from the success rate."""
    from pnmpc.campaign.report import _page

    def row(speed, status, out_s):
        return {
            "speed": speed,
            "perception": True,
            "status": status,
            "time_out_of_view_s": out_s,
            "min_c_beta": 0.7,
            "c_beta_margin": -0.066,
            "tracking_rms_x_m": 0.1,
        }

    rows = [row(1.0, "completed", 0.0), row(1.0, "completed", 0.5), row(4.0, "completed", 0.0)]
    rows += [row(4.0, "diverged", 1.0)] * 3
    lines = _page(rows, "speed", tmp_path / "p.png", "t")
    table = [ln.split(" | ") for ln in lines if ln.startswith("| all runs")]
    # mode, value, runs, success, diverged, ...
    assert [(t[1], t[2], t[3], t[4]) for t in table] == [("1.0", "2", "0.50", "0.00"), ("4.0", "4", "0.25", "0.75")]
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_first_loss_reports_the_speed_reached_before_the_view_was_lost():
    import numpy as np

    from pnmpc.campaign.worker import first_loss

    t = np.arange(6) * 0.1
    speed = np.array([0.5, 2.0, 1.0, 0.2, 3.0, 3.0])  # lost at t = 0.3, near a turn-around
    log = {
        "t": t,
        "cb1": np.array([0.9, 0.9, 0.8, 0.7, 0.6, 0.9]),
        "featv1_x": speed,
        "featv1_y": np.zeros(6),
        "featv1_z": np.zeros(6),
    }
    got = first_loss(log, cos_alpha=0.75)
    assert got == {"first_loss_t_s": pytest.approx(0.3, abs=1e-15), "first_loss_marker_peak_speed_mps": 2.0}
    assert first_loss(log, cos_alpha=0.5) == {"first_loss_t_s": None, "first_loss_marker_peak_speed_mps": None}


@DASK
def test_cli_campaign_runs_and_reports(tmp_path, capsys):
    from pnmpc.cli import main

    path = _write(tmp_path, BASE.replace("duration_s: 1.0", "duration_s: 0.5") + "seeds: [0, 1]\n")
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "2 runs (0 done before, 2 now" in text and "2 completed" in text
    assert main(["campaign", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 2  # no --resume
    assert "holds a campaign already" in capsys.readouterr().err
    assert main(["campaign", str(path), "--out", str(out), "--quiet", "--resume"]) == 0  # nothing to do: no cluster
    assert "2 done before, 0 now" in capsys.readouterr().out
    assert main(["campaign", "report", str(out)]) == 0
    assert "2 runs: 2 completed, 0 diverged, 0 failed" in (out / "report.md").read_text()


def test_missing_extra_is_named(tmp_path, monkeypatch):
    import sys

    from pnmpc.campaign import read_table, run_campaign

    spec = parse_campaign(BASE, source="c.yaml")
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(CampaignError, match=r"dask\[distributed\] and pyarrow .*pip install 'pnmpc\[campaign\]'"):
        run_campaign(spec, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()  # refused before anything was written
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(CampaignError, match=r"pyarrow.*pnmpc\[campaign\]"):
        read_table(tmp_path)


def test_a_diverged_run_gets_its_metrics_from_a_second_pass_with_a_log(monkeypatch, tmp_path):

    import pnmpc.sim
    from pnmpc.campaign import execute_run
    from pnmpc.sim import SimulationDivergedError, write_summary

    calls = []

    def fake_simulate(scenario, out_dir=None, seed=None, progress=True, *, plots=True):
        calls.append(out_dir)
        if out_dir is not None:  # what the loop leaves next to a log when it diverges
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            (out / "log.csv").write_text(
                "t,cb1,featv1_x,featv1_y,featv1_z,status\n0,0.9,1.0,0,0,ok\n0.005,0.9,2.5,0,0,ok\n0.01,0.5,1.5,0,0,ok\n"
            )
            write_summary(out / "summary.json", {"status": "failed: diverged", "min_c_beta": 0.5, "cos_alpha": 0.766})
        raise SimulationDivergedError("diverged at t = 0.015 s")

    monkeypatch.setattr(pnmpc.sim, "simulate", fake_simulate)
    run = parse_campaign(BASE, source="c.yaml").runs[0]
    got = execute_run(run, str(tmp_path))
    assert got["record"]["status"] == "diverged" and "diverged at t = 0.015 s" in got["record"]["error"]
    assert len(calls) == 2 and calls[0] is None and not Path(calls[1]).exists()  # the scratch folder is gone
    assert got["summary"]["min_c_beta"] == 0.5
    assert got["record"]["first_loss_t_s"] == pytest.approx(0.01, abs=1e-15)
    assert got["record"]["first_loss_marker_peak_speed_mps"] == 2.5
    assert 0.0 < got["record"]["rerun_wall_s"] < 10.0  # the second pass was timed


def test_resume_refuses_a_folder_of_another_campaign_and_the_report_points_to_resume(tmp_path):
    """--resume continues the same campaign (a changed file of it too); another one's folder is refused untouched."""
    from pnmpc.campaign import run_campaign
    from pnmpc.campaign.report import write_report

    out = tmp_path / "camp"
    out.mkdir()
    mark = out / "campaign.json"
    mark.write_text('{"name": "first", "runs": 3}\n')
    other = parse_campaign(
        BASE.replace("name: t", "name: other") + "grid: {camera.latency_s: [0.0]}\n", source="o.yaml"
    )
    with pytest.raises(CampaignError, match=r"holds campaign 'first', not 'other'.*another --out") as info:
        run_campaign(other, out, workers=1, resume=True, progress=False, echo=lambda m: None)
    assert "\n" not in str(info.value)
    assert mark.read_text() == '{"name": "first", "runs": 3}\n' and sorted(p.name for p in out.iterdir()) == [
        "campaign.json"
    ]
    mark.write_text("{not json")
    with pytest.raises(CampaignError, match=r"campaign\.json that cannot be read"):
        run_campaign(other, out, workers=1, resume=True, progress=False, echo=lambda m: None)
    # stopped before its table was written (e.g. killed): the report says how to finish it
    with pytest.raises(CampaignError, match=r"no campaign.parquet yet; finish the campaign with .*--resume"):
        write_report(out)


@pytest.mark.parametrize("address", ["nonsense", "tcp://host", "tcp://host:port", "foo://host:1", ""])
def test_a_bad_scheduler_address_is_one_line_before_anything_is_written(address, tmp_path, capsys):
    from pnmpc.campaign import run_campaign
    from pnmpc.cli import main

    spec = parse_campaign(BASE, source="c.yaml")
    if address:  # "" means no --scheduler to run_campaign (a local cluster): the CLI's case below
        with pytest.raises(CampaignError, match="not a scheduler address like tcp://host:8786") as info:
            run_campaign(spec, tmp_path / "out", scheduler=address, progress=False, echo=lambda m: None)
        assert "\n" not in str(info.value)
        assert not (tmp_path / "out").exists()
    path = _write(tmp_path, BASE + "grid: {camera.latency_s: [0.0]}\n")
    assert main(["campaign", str(path), "--out", str(tmp_path / "cli"), "--scheduler", address or " "]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pnmpc: error: --scheduler") and "\n" not in err and "Traceback" not in err, err
    assert not (tmp_path / "cli").exists()


def test_dry_run_counts_the_runs_and_those_done_without_running(tmp_path, capsys):
    from pnmpc.cli import main

    path = _write(tmp_path, BASE + "grid: {camera.latency_s: [0.0, 0.01, 0.02]}\nseeds: [0, 1]\n")
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out.strip()
    assert text == (
        f"campaign t: 6 runs: camera.latency_s (3 values); 2 seed(s); 0 of them finished in {out} (--resume skips those)"
    )
    assert not out.exists()  # nothing written


@DASK
def test_a_local_cluster_starts_no_more_workers_than_runs():
    from pnmpc.campaign.runner import _client

    with _client(None, 3, 1) as client:
        assert len(client.scheduler_info()["workers"]) == 1


@DASK
def test_sigterm_to_the_whole_job_keeps_the_finished_runs_and_dry_run_counts_them(tmp_path, capsys):
    """As SLURM's time limit: SIGTERM to every process of the job (client, nannies, workers)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from pnmpc.campaign import read_table
    from pnmpc.cli import main

    path = _write(tmp_path, BASE.replace("duration_s: 1.0", "duration_s: 2.0") + "seeds: [0, 1, 2, 3, 4, 5, 6, 7]\n")
    out = tmp_path / "out"
    command = [sys.executable, "-c", "import sys; from pnmpc.cli import main; sys.exit(main())"]
    proc = subprocess.Popen(
        [*command, "campaign", str(path), "--out", str(out), "--quiet", "--workers", "2"],
        start_new_session=True,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.time() + 120
        while not (out / "runs").is_dir() or len(list((out / "runs").iterdir())) < 2:
            assert time.time() < deadline and proc.poll() is None, "the campaign did not start"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "continue with --resume" in err, err
    rows = read_table(out)
    assert 1 <= len(rows) < 8 and all(r["status"] == "completed" for r in rows)  # no run blamed for the signal
    assert main(["campaign", str(path), "--out", str(out), "--dry-run"]) == 0
    assert f"8 runs: no axes; 8 seed(s); {len(rows)} of them finished" in capsys.readouterr().out
