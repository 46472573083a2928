"""Run log: round trip, crash safety (SIGKILL), torn files, and ``activetrack metrics`` on a hand-made log."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from hsr_bridge.runlog import RunLogOptions, RunLogWriter, read_run, records_for_metrics
from tracker.config import TrackerConfig
from tracker.snapshot import Snapshot
from tracker.types import Action, BoxOccluder, CameraIntrinsics, Command, Detection, Frame, RobotConfiguration, SphereOccluder
from webui import cli

INTR = CameraIntrinsics.from_fov(160, 120)
REPO = Path(__file__).resolve().parents[1]


def make_snapshot(k: int, rng: np.random.Generator, *, t: float | None = None, belief=None, detected=True,
                  action=Action.TRACK, estimate=None, failed=False, n=40) -> Snapshot:
    return Snapshot(
        t=0.1 * k if t is None else t,
        q=RobotConfiguration(*rng.normal(size=5)),
        particles=rng.normal(size=(n, 3)).astype(np.float32),
        weights=np.full(n, 1.0 / n),
        estimate=rng.normal(size=3) if estimate is None else np.asarray(estimate, dtype=float),
        context_belief=rng.dirichlet(np.ones(4)) if belief is None else np.asarray(belief, dtype=float),
        theta=np.array([1.0 if detected else 0.0, 0.0, 1.0, 0.0]),
        action=action,
        action_status="running",
        override="auto",
        q_star=rng.normal(size=5),
        candidates=np.zeros((3, 5)),
        candidate_utility=np.array([0.1, 0.7, -0.2]),
        command=Command(vx=float(rng.normal()), vy=0.0, wz=0.1, pan=0.3, tilt=None),
        detections=(Detection("target", (1.0, 2.0, 30.0, 40.0), 0.9, (1.0, 2.0, 0.5)), Detection("person", (5.0, 5.0, 9.0, 9.0))),
        occluders=(SphereOccluder((1.0, 1.0, 0.5), 0.2, "marker1"), BoxOccluder((2.0, 0.0, 0.4), (0.5, 0.5, 0.8), "table")),
        cycle_latency_s=0.01 * k,
        stopped=k % 2 == 0,
        failed=failed,
        events=(f"event {k}",),
        relocation=np.array([[0.1 * (k % 10), 2.5], [np.nan, np.nan], [0.4, 6.0 + k]]),
    )


def make_frame(snap: Snapshot) -> Frame:
    angles = np.linspace(-2.1, 2.1, 7)
    ranges = np.array([1.0, 2.0, np.inf, 3.0, 0.5, np.nan, 4.0])
    return Frame(t=snap.t, q=snap.q, intrinsics=INTR, detections=snap.detections,
                 depth=np.ones((120, 160), np.float32), scan=(angles, ranges))


def test_round_trip_of_n_cycles(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "run.mcap"
    snaps = [make_snapshot(k, rng) for k in range(25)]
    truths = [{"target_position": rng.normal(size=3), "target_visible": bool(k % 3), "people": [[1.0, 2.0, 0.0]]} for k in range(25)]
    cfg = TrackerConfig().replace(planner__max_trials=7)
    with RunLogWriter(path, config=cfg, metadata={"scenario": "occlusion"}, options=RunLogOptions(max_particles=10)) as w:
        for s, g in zip(snaps, truths):
            w.write_cycle(s, make_frame(s), g)
        w.write_operator_event(1.5, "add_occluder", "marker1 at (1, 1, 0.5)")
    run = read_run(path, with_particles=True)
    assert not run.truncated
    assert run.metadata["scenario"] == "occlusion" and run.config == cfg
    assert [s.cycle for s in run.snapshots] == list(range(25))
    for s, r, g, gr in zip(snaps, run.snapshots, truths, run.ground_truth):
        assert r.t == s.t and np.array_equal(r.q, s.q.as_array())
        assert np.array_equal(r.estimate, s.estimate) and np.array_equal(r.context_belief, s.context_belief)
        assert np.array_equal(r.theta, s.theta) and np.array_equal(r.q_star, s.q_star)
        assert r.believed_context == int(np.argmax(s.context_belief)) and r.target_detected
        assert r.action == int(s.action) and r.action_status == "running" and r.override == "auto"
        assert r.command == s.command
        assert r.detections == s.detections and r.occluders == s.occluders
        assert r.num_particles == 40 and r.num_candidates == 3 and r.best_utility == 0.7
        assert r.cycle_latency_s == s.cycle_latency_s and r.stopped == s.stopped and r.events == s.events
        np.testing.assert_array_equal(r.relocation, s.relocation)   # NaN where the method computes none
        assert np.array_equal(gr.target_position, g["target_position"]) and gr.target_visible == g["target_visible"]
        assert gr.data == {"people": [[1.0, 2.0, 0.0]]}
    # Frames: no images by default; inf and NaN ranges both come back as NaN ("no return").
    fr = run.frames[4]
    assert fr.depth_shape == (120, 160) and not fr.has_rgb and fr.intrinsics["width"] == 160
    assert np.array_equal(fr.scan[0], np.linspace(-2.1, 2.1, 7))
    np.testing.assert_array_equal(fr.scan[1], [1.0, 2.0, np.nan, 3.0, 0.5, np.nan, 4.0])
    # Particles: every 4th of 40 (max 10), as float32, with their weights.
    p = run.particles[7]
    assert p.cycle == 7 and np.array_equal(p.positions, snaps[7].particles[::4]) and np.allclose(p.weights, 1 / 40)
    assert [(e.t, e.kind) for e in run.operator_events] == [(1.5, "add_occluder")]
    recs = records_for_metrics(run)
    assert recs[5].truth_position == tuple(truths[5]["target_position"]) and recs[5].truth_visible == truths[5]["target_visible"]


def test_a_logged_cycle_gives_the_metrics_the_same_record_as_the_live_one(tmp_path):
    """Truth from the fake HSR's topic, sometimes partial or missing: the record read back is the live one."""
    from hsr_bridge.ros.ros_robot import RosGroundTruth
    from tracker.metrics import CycleRecord

    rng = np.random.default_rng(4)
    snaps = [make_snapshot(k, rng, detected=k % 2 == 0, action=None if k == 0 else Action.SEARCH) for k in range(12)]
    truths = [None if k % 5 == 4 else RosGroundTruth(
        t=0.1 * k, target_position=None if k % 3 == 0 else (1.0, 2.0, 0.5), target_visible=None if k % 4 == 0 else k < 6,
        target_status="visible", q=None, data={"people": [[1.0, 2.0, 0.0]]}) for k in range(12)]
    with RunLogWriter(tmp_path / "ros.mcap") as w:
        for s, g in zip(snaps, truths):
            w.write_cycle(s, None, g)
    run = read_run(tmp_path / "ros.mcap")
    live = [CycleRecord.from_snapshot(s, g) for s, g in zip(snaps, truths)]
    assert records_for_metrics(run) == live
    assert [r.truth_position for r in live[:4]] == [None, (1.0, 2.0, 0.5), (1.0, 2.0, 0.5), None]
    assert [r.truth_visible for r in live[:6]] == [None, True, True, True, None, True]
    assert run.ground_truth[1].data == {"t": 0.1, "target_status": "visible", "q": None, "data": {"people": [[1.0, 2.0, 0.0]]}}


def test_images_when_asked(tmp_path):
    """RGB (lossless PNG) comes back pixel for pixel, depth (16UC1) to the millimetre with its unknown pixels
    (NaN, beyond 65.535 m) as NaN; without ``include_images`` there are none, and the replay says so."""
    from webui.replay import NO_IMAGES_NOTE, load_cycles, replay_notes

    rng = np.random.default_rng(2)
    s = make_snapshot(0, rng)
    rgb = rng.integers(0, 255, size=(120, 160, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 4.0, size=(120, 160)).astype(np.float32)
    depth[3, 4], depth[5, 6] = np.nan, 70.0
    frame = Frame(t=s.t, q=s.q, intrinsics=INTR, depth=depth, rgb=rgb)
    with RunLogWriter(tmp_path / "img.mcap", include_images=True) as w:
        w.write_cycle(s, frame)
    run = read_run(tmp_path / "img.mcap", with_images=True)
    assert [r.cycle for r in run.rgb] == [0] and np.array_equal(run.rgb[0].pixels, rgb)
    want = np.where(depth <= 65.535, np.round(depth.astype(np.float64) * 1000) / 1000, np.nan)
    np.testing.assert_allclose(run.depth[0].pixels, want, rtol=0, atol=1e-6)
    assert np.isnan(run.depth[0].pixels[5, 6]) and np.isnan(run.depth[0].pixels).sum() == 2
    replayed = load_cycles(run)[0].frame
    assert np.array_equal(replayed.rgb, rgb) and replay_notes(run) == []
    with RunLogWriter(tmp_path / "none.mcap", camera_preview=False) as w:
        w.write_cycle(s, frame)
    run = read_run(tmp_path / "none.mcap", with_images=True)
    assert not run.rgb and not run.depth and not run.preview and not run.images_logged
    assert load_cycles(run)[0].frame.rgb is None and run.metadata["camera_preview"] == "off"
    assert replay_notes(run) == [NO_IMAGES_NOTE] and "not logged" in NO_IMAGES_NOTE


def test_torn_file_reads_as_a_prefix(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "full.mcap"
    with RunLogWriter(path) as w:
        for k in range(60):
            w.write_cycle(make_snapshot(k, rng), None)
            if k % 10 == 9:
                w.flush()  # six chunks
    data = path.read_bytes()
    full = read_run(path)
    assert len(full.snapshots) == 60
    counts = []
    for cut in np.linspace(200, len(data) - 1, 9).astype(int):
        torn = tmp_path / f"torn{cut}.mcap"
        torn.write_bytes(data[:cut])
        run = read_run(torn)
        assert run.truncated
        n = len(run.snapshots)
        assert [s.cycle for s in run.snapshots] == list(range(n))
        assert all(np.array_equal(a.estimate, b.estimate) for a, b in zip(run.snapshots, full.snapshots))
        counts.append(n)
    assert counts == sorted(counts) and counts[-1] >= 50
    with pytest.raises(ValueError, match="not an MCAP"):
        (tmp_path / "junk.mcap").write_bytes(b"hello world, not mcap at all")
        read_run(tmp_path / "junk.mcap")


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {repo!r})
    from tests.test_runlog import make_snapshot
    from hsr_bridge.runlog import RunLogWriter
    rng = np.random.default_rng(0)
    w = RunLogWriter({path!r})
    k = 0
    while True:
        w.write_cycle(make_snapshot(k, rng, n=200), None)
        print(k, repr(time.time()), flush=True)
        k += 1
        time.sleep(0.02)
""")


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(repo=str(REPO), path=str(path))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    written: list[tuple[int, float]] = []
    try:
        # Let it write for about 2.5 s of wall time.
        start = None
        while True:
            line = proc.stdout.readline()
            if not line:
                pytest.fail(f"child died: {proc.stderr.read()}")
            k, wall = line.split()
            written.append((int(k), float(wall)))
            start = start or float(wall)
            if float(wall) - start > 2.5:
                break
    finally:
        kill_time = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        rest, _ = proc.communicate(timeout=10)
    written += [(int(a), float(b)) for a, b in (ln.split() for ln in rest.splitlines() if ln.strip())]
    assert proc.returncode == -signal.SIGKILL
    run = read_run(path)
    assert run.truncated  # no summary: the writer never finished
    got = [s.cycle for s in run.snapshots]
    assert got == list(range(len(got)))  # a clean prefix
    # Every cycle written more than 1 s before the kill survived.
    old = [k for k, wall in written if wall < kill_time - 1.0]
    assert old and len(got) > max(old), (len(got), max(old), len(written))
    assert len(got) >= 0.5 * len(written)


def _hand_made_log(path: Path) -> None:
    """50 cycles at 10 Hz, with two losses (numbers below are worked out in the test)."""
    rng = np.random.default_rng(5)
    truth = np.array([2.0, 1.0, 0.8])
    V, O, D = [0.97, 0.01, 0.01, 0.01], [0.1, 0.8, 0.05, 0.05], [0.1, 0.05, 0.8, 0.05]
    with RunLogWriter(path, config=TrackerConfig()) as w:
        for k in range(50):
            t = 0.1 * k
            if k < 10:  # tracking, t 0.0-0.9
                kw = dict(belief=V, detected=True, action=Action.TRACK, estimate=truth + 0.05)
            elif k < 25:  # lost at t = 1.0; searching
                kw = dict(belief=D, detected=False, action=Action.SEARCH, estimate=truth + 3.0)
            elif k < 30:  # t 2.5-2.9: a detection, but the estimate is 1.0 m off the truth
                kw = dict(belief=D, detected=True, action=Action.SEARCH, estimate=truth + np.array([1.0, 0, 0]))
            elif k < 40:  # t = 3.0: re-located (0.1 m off) by the Search; Track from the next cycle
                kw = dict(belief=V, detected=True, action=Action.SEARCH if k == 30 else Action.TRACK,
                          estimate=truth + np.array([0.1, 0, 0]))
            else:  # lost at t = 4.0 behind an occluder; declared failed at t = 4.5
                kw = dict(belief=O, detected=False, action=Action.ACTIVE_MOVE, estimate=truth, failed=k >= 45)
            w.write_cycle(make_snapshot(k, rng, t=t, **kw), None, {"target_position": truth, "target_visible": k < 40})
    # Worked answers (relocation distance 0.5 m, the default):
    #  loss 1: 1.0 -> 3.0 s, re-located during Search: 2.0 s.  loss 2: 4.0 -> 4.5 s, failed (ActiveMove).
    #  SR = 1/2; SR(search) = 1, SR(active_move) = 0; ART = 2.0 s; FT = 4.5 s.
    #  TR: believed Visible for cycles 0-9 and 30-39 = 2.0 s of 5.0 s = 0.4; truly visible 4.0/5.0 = 0.8.


def test_metrics_command_on_a_hand_made_log(tmp_path, capsys):
    path = tmp_path / "hand.mcap"
    _hand_made_log(path)
    assert cli.main(["metrics", str(path)]) == 0
    out = capsys.readouterr().out
    assert "SR  success ratio     0.500  (1/2 losses re-located)" in out
    assert "TR  tracking ratio    0.400  (target truly visible 0.800)" in out
    assert "ART restoring time    2.00 s" in out
    assert "FT  failure time      n/a" in out
    assert cli.main(["metrics", str(path), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["success_ratio"] == 0.5 and m["sr_search"] == 1.0 and m["sr_active_move"] == 0.0
    assert m["art_s"] == pytest.approx(2.0) and m["failure_time_s"] is None and m["declared_failure_time_s"] == pytest.approx(4.5)
    assert m["tracking_ratio"] == pytest.approx(0.4) and m["believed_visible_ratio"] == pytest.approx(0.4) and m["true_visible_ratio"] == pytest.approx(0.8)
    # With a 1.5 m relocation distance the off-by-1.0-m detection at 2.5 s already counts.
    assert cli.main(["metrics", str(path), "--json", "--relocation-distance", "1.5"]) == 0
    assert json.loads(capsys.readouterr().out)["art_s"] == pytest.approx(1.5)
    # A missing file is a clear error, not a traceback.
    assert cli.main(["metrics", str(tmp_path / "nope.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_metrics_from_the_log_equal_the_live_metrics_of_a_simulated_run(tmp_path):
    """The occlusion scenario for 12 s (the box slides in after 4-6 s), logged through the runner listener; SR/TR/ART/FT recomputed
    from the file alone equal those computed live from the snapshots and the simulator's truth."""
    from hsr_bridge.runlog import make_listener, metrics_of_run
    from hsr_bridge.sim import SimulatedHSR
    from tracker.agent import TrackerAgent
    from tracker.metrics import CycleRecord, compute_metrics
    from tracker.runner import AgentRunner

    cfg = TrackerConfig().replace(particles__num_particles=400, particles__ess_threshold=200.0,
                                  planner__time_budget_s=0.02, view_selection__num_candidates=64)
    sim = SimulatedHSR(None, "occlusion", cfg, seed=7)
    agent = TrackerAgent(cfg, world=sim.world.world_map(), seed=7)
    runner = AgentRunner(sim, agent)
    live: list[CycleRecord] = []

    def record(snap, frame):
        gt = sim.ground_truth()
        live.append(CycleRecord(t=snap.t, believed_context=int(np.argmax(snap.context_belief)),
                                action=None if snap.action is None else int(snap.action),
                                target_detected=bool(snap.theta[0] > 0.5), estimate=tuple(map(float, snap.estimate)),
                                failed=snap.failed, truth_position=tuple(map(float, gt.target_position_odom)),
                                truth_visible=bool(gt.target_visible)))

    path = tmp_path / "sim.mcap"
    with RunLogWriter(path, config=cfg) as w:
        runner.add_listener(make_listener(w, agent=agent, ground_truth=sim.ground_truth))
        runner.add_listener(record)
        agent.set_override("auto")  # an operator input, to be logged
        runner.run(until_t=12.0)
    run = read_run(path)
    assert len(run.snapshots) == len(live) >= 110
    assert [e.kind for e in run.operator_events] == ["override"]
    assert records_for_metrics(run) == live
    assert metrics_of_run(run) == compute_metrics(live)


def test_a_run_of_several_targets_is_scored_per_target_from_its_log_as_it_was_live(tmp_path, capsys):
    """two_targets for 10 s, logged; each target's criteria recomputed from the file alone equal the ones
    scored live from its part of each snapshot and its own truth, and ``activetrack metrics`` prints them."""
    from hsr_bridge.runlog import make_listener, metrics_of_run
    from hsr_bridge.sim import SimulatedHSR, track_world_targets
    from tracker.agent import TrackerAgent
    from tracker.metrics import CycleRecord, compute_metrics, overall_metrics
    from tracker.runner import AgentRunner

    sim = SimulatedHSR(None, "two_targets", TrackerConfig(), seed=3)
    cfg = track_world_targets(TrackerConfig().replace(particles__num_particles=400, particles__ess_threshold=200.0,
                                                      planner__max_trials=20, view_selection__num_candidates=64), sim.world)
    agent = TrackerAgent(cfg, world=sim.world.world_map(), seed=3)
    runner = AgentRunner(sim, agent)
    live: dict[str, list[CycleRecord]] = {"bottle": [], "mug": []}

    def record(snap, frame):
        gt = sim.ground_truth()
        for part in snap.targets:
            live[part.name].append(CycleRecord.from_snapshot(part, gt.of_target(part.name)))

    path = tmp_path / "two.mcap"
    with RunLogWriter(path, config=cfg) as w:
        runner.add_listener(make_listener(w, agent=agent, ground_truth=sim.ground_truth))
        runner.add_listener(record)
        runner.run(until_t=10.0)
    run = read_run(path)
    assert [p.name for p in run.snapshots[0].targets] == ["bottle", "mug"]
    per_target = {}
    for name, records in live.items():
        assert len(records) >= 95 and records_for_metrics(run, target=name) == records
        per_target[name] = metrics_of_run(run, target=name)
        assert per_target[name] == compute_metrics(records)
    assert per_target["bottle"].tracking_ratio != per_target["mug"].tracking_ratio  # two targets, two scores
    assert cli.main(["metrics", "--json", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["targets"]["mug"]["tracking_ratio"] == pytest.approx(per_target["mug"].tracking_ratio)
    overall = overall_metrics({n: m.as_dict() for n, m in per_target.items()})
    assert out["tracking_ratio"] == pytest.approx(overall["tracking_ratio"])
    assert overall["tracking_ratio"] == pytest.approx((per_target["bottle"].tracking_ratio + per_target["mug"].tracking_ratio) / 2)


# ------------------------------------------------------------------------ the first (all-JSON) format
OLD_LOG = REPO / "tests" / "data" / "runlog_v1_json.mcap"


def test_a_log_of_the_first_all_json_format_still_reads_and_replays():
    """``tests/data/runlog_v1_json.mcap`` was written by the all-JSON writer (format 1) before the CDR channels:
    4 cycles at t = 0.1 k (k = 1..4), 8 particles (x = 0.1 i + k - 1 ...) decimated to every 2nd, 8x6 images."""
    from webui.replay import load_cycles, replay_notes

    run = read_run(OLD_LOG, with_particles=True, with_images=True)
    assert not run.truncated and run.metadata["format"] == "activetrack run log 1" and run.config == TrackerConfig()
    assert [s.cycle for s in run.snapshots] == [0, 1, 2, 3]
    for k, s in enumerate(run.snapshots):
        assert s.t == pytest.approx(0.1 * (k + 1)) and np.array_equal(s.estimate, [2.0 + k, 1.0, 0.8])
        assert s.command == Command(vx=0.1 * k, vy=0.0, wz=-0.05, pan=0.2, tilt=None)
    p = run.particles[1]
    expected = (np.arange(24, dtype=np.float32).reshape(8, 3) * 0.1 + 1)[::2]
    assert p.cycle == 1 and np.array_equal(p.positions, expected)
    np.testing.assert_allclose(p.weights, np.arange(1, 9, 2) / 36.0, rtol=1e-6)
    assert run.rgb[2].pixels.shape == (6, 8, 3) and np.array_equal(run.rgb[2].pixels[0, :, 1], np.arange(8) * 30)
    assert np.all(run.depth[3].pixels == 4.5)
    assert [(e.kind, e.detail) for e in run.operator_events] == [("override", "auto")]
    assert [g.target_visible for g in run.ground_truth] == [True, True, False, True]
    cycles = load_cycles(run)
    assert np.array_equal(cycles[2].frame.rgb, run.rgb[2].pixels) and replay_notes(run) == []


def test_metrics_of_the_first_format(capsys):
    """Believed Visible at cycles 0, 1, 3 (Occluded at 2), detected likewise: 3 of 4 cycles of 0.1 s."""
    assert cli.main(["metrics", str(OLD_LOG), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["cycles"] == 4 and m["truncated"] is False
    assert m["believed_visible_ratio"] == pytest.approx(0.75) and m["true_visible_ratio"] == pytest.approx(0.75)


# ---------------------------------------------------------------------- empty and truncated logs
def test_metrics_refuses_an_empty_log_and_flags_a_truncated_one(tmp_path, capsys):
    with RunLogWriter(tmp_path / "empty.mcap"):
        pass
    (tmp_path / "zero.mcap").write_bytes(b"")
    for name in ("empty.mcap", "zero.mcap"):
        assert cli.main(["metrics", str(tmp_path / name)]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1 and "no cycles were logged" in err
    rng = np.random.default_rng(6)
    path = tmp_path / "full.mcap"
    with RunLogWriter(path) as w:
        for k in range(40):
            w.write_cycle(make_snapshot(k, rng), None)
            if k % 10 == 9:
                w.flush()
    data = path.read_bytes()
    half = tmp_path / "half.mcap"
    half.write_bytes(data[:len(data) // 2])
    n = len(read_run(half).snapshots)
    assert 0 < n < 40
    assert cli.main(["metrics", str(half), "--json"]) == 0
    out, err = capsys.readouterr()
    m = json.loads(out)
    assert m["truncated"] is True and m["cycles"] == n
    assert err.count("\n") == 1 and "is truncated" in err and f"the {n} cycles before the tear" in err
    assert cli.main(["metrics", str(half)]) == 0
    out, err = capsys.readouterr()
    assert f"({n} cycles, " in out and "truncated" in out and err.count("\n") == 1
    assert cli.main(["metrics", str(path), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["truncated"] is False and err == ""


def test_replay_says_a_log_is_truncated(tmp_path):
    from webui.replay import replay_notes

    rng = np.random.default_rng(7)
    path = tmp_path / "full.mcap"
    with RunLogWriter(path, include_images=True) as w:
        for k in range(30):
            s = make_snapshot(k, rng)
            w.write_cycle(s, Frame(t=s.t, q=s.q, intrinsics=INTR, rgb=np.full((120, 160, 3), k, np.uint8)))
            if k % 10 == 9:
                w.flush()
    data = path.read_bytes()
    (tmp_path / "torn.mcap").write_bytes(data[:len(data) * 2 // 3])
    run = read_run(tmp_path / "torn.mcap", with_images=True)
    notes = replay_notes(run)
    assert run.truncated and len(notes) == 1 and notes[0].startswith("the run log is truncated")
    assert f"it plays the {len(run.snapshots)} cycles before the tear" in notes[0]


# ---------------------------------------------------------------------------------------- rotation
def _write(path: Path, snaps, truths, options: RunLogOptions | None = None, *, flush_each: bool = False) -> RunLogWriter:
    with RunLogWriter(path, config=TrackerConfig(), metadata={"scenario": "occlusion"}, options=options) as w:
        for k, (s, g) in enumerate(zip(snaps, truths)):
            w.write_cycle(s, make_frame(s), g)
            if k % 7 == 3:
                w.write_operator_event(s.t, "marker", f"m{k}")
            if flush_each:
                w.flush()
    return w


def _cycles(n: int, seed: int = 11):
    rng = np.random.default_rng(seed)
    truth = np.array([2.0, 1.0, 0.8])
    seen, lost = [0.97, 0.01, 0.01, 0.01], [0.1, 0.05, 0.8, 0.05]   # a loss every 3 s, re-located 1 s later
    snaps = [make_snapshot(k, rng, detected=k % 30 < 20, belief=seen if k % 30 < 20 else lost, action=Action.SEARCH,
                           estimate=truth + (0.05 if k % 30 < 20 else 2.0)) for k in range(n)]
    truths = [{"target_position": truth, "target_visible": k % 30 < 20} for k in range(n)]
    return snaps, truths


def _same_records(a, b, *, ignore: tuple[str, ...] = ()) -> bool:
    """Record lists equal field by field (arrays by value, NaN equal to NaN), but for the fields in ``ignore``."""
    import dataclasses

    def same(x, y) -> bool:
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            return np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
        if isinstance(x, tuple) and isinstance(y, tuple):
            return len(x) == len(y) and all(same(u, v) for u, v in zip(x, y))
        return x == y

    return len(a) == len(b) and all(
        same(getattr(r, f.name), getattr(q, f.name)) for r, q in zip(a, b) for f in dataclasses.fields(r) if f.name not in ignore)


def test_a_rotated_log_reads_as_the_same_run_as_an_unrotated_one(tmp_path, capsys):
    """The same 95 cycles (0.1 s apart) with and without rotation at 2 s of log time: 5 parts, each a complete MCAP
    file of its own, which read_run, `activetrack metrics` and the replay read as one run, record for record."""
    from hsr_bridge.runlog import metrics_of_run, part_path, run_parts
    from webui.replay import load_cycles, replay_notes

    snaps, truths = _cycles(95)
    _write(tmp_path / "flat.mcap", snaps, truths, RunLogOptions(part_max_s=0, part_max_bytes=0))
    w = _write(tmp_path / "run.mcap", snaps, truths, RunLogOptions(part_max_s=2.0))
    names = ["run.mcap", "run.001.mcap", "run.002.mcap", "run.003.mcap", "run.004.mcap"]
    assert [p.name for p in w.parts] == names == [p.name for p in run_parts(tmp_path / "run.mcap")]
    assert part_path(tmp_path / "run.mcap", 3) == tmp_path / "run.003.mcap"
    flat, rotated = read_run(tmp_path / "flat.mcap"), read_run(tmp_path / "run.mcap")
    assert [p.name for p in rotated.parts] == names and flat.parts == [tmp_path / "flat.mcap"]
    assert not rotated.truncated and rotated.notes == [] and replay_notes(rotated) == replay_notes(flat)
    assert [s.cycle for s in rotated.snapshots] == list(range(95))
    assert _same_records(rotated.snapshots, flat.snapshots, ignore=("wall_time",))   # the time of writing differs
    assert _same_records(rotated.frames, flat.frames) and _same_records(rotated.ground_truth, flat.ground_truth)
    assert [(e.t, e.kind, e.detail) for e in rotated.operator_events] == [(e.t, e.kind, e.detail) for e in flat.operator_events]
    assert records_for_metrics(rotated) == records_for_metrics(flat)
    assert metrics_of_run(rotated) == metrics_of_run(flat)
    assert len(load_cycles(rotated)) == 95
    # Each part stands alone: a complete file (not truncated) with the run's metadata, its number and run_id.
    runs = [read_run(tmp_path / n, all_parts=False) for n in names]
    assert all(not r.truncated and len(r.parts) == 1 for r in runs)
    assert [r.metadata["part"] for r in runs] == ["0", "1", "2", "3", "4"]
    assert {r.metadata["run_id"] for r in runs} == {w.run_id} and all(r.config == TrackerConfig() for r in runs)
    assert [len(r.snapshots) for r in runs] == [20, 20, 20, 20, 15]   # 2 s of log time each
    # The metrics command: the same figures, and the parts named.
    assert cli.main(["metrics", str(tmp_path / "flat.mcap"), "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert cli.main(["metrics", str(tmp_path / "run.mcap"), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert len(b.pop("parts")) == 5 and len(a.pop("parts")) == 1 and a == b and b["cycles"] == 95
    assert cli.main(["metrics", str(tmp_path / "run.mcap")]) == 0
    out = capsys.readouterr().out
    assert "(95 cycles, 9.5 s, 5 parts)" in out and "SR  success ratio     1.000  (3/3 losses re-located)" in out


def test_rotation_by_size_keep_parts_and_an_earlier_runs_parts(tmp_path):
    """A part ends at part_max_bytes (flushed each cycle here, so it exceeds the limit by at most one cycle); with
    keep_parts the oldest are deleted and the rest still reads, from the first kept part on; a new run at the same
    path deletes the parts of the earlier one."""
    from hsr_bridge.runlog import run_parts

    snaps, truths = _cycles(60)
    one_cycle = 20_000
    limit = 60_000
    w = _write(tmp_path / "run.mcap", snaps, truths, RunLogOptions(part_max_bytes=limit, part_max_s=0), flush_each=True)
    sizes = [p.stat().st_size for p in w.parts]
    assert len(sizes) >= 3 and max(sizes) <= limit + one_cycle and sum(sizes) == w.bytes_written()
    assert [s.cycle for s in read_run(tmp_path / "run.mcap").snapshots] == list(range(60))

    kept = _write(tmp_path / "keep.mcap", snaps, truths, RunLogOptions(part_max_s=1.0, keep_parts=2))
    assert [p.name for p in kept.parts] == ["keep.004.mcap", "keep.005.mcap"] == [p.name for p in run_parts(tmp_path / "keep.mcap")]
    run = read_run(tmp_path / "keep.mcap")
    assert [s.cycle for s in run.snapshots] == list(range(40, 60)) and not run.truncated
    assert run.notes == ["the first 4 part(s) of this run were deleted (keep_parts): it is read from keep.004.mcap on"]
    with pytest.raises(FileNotFoundError):
        read_run(tmp_path / "nothing.mcap")

    _write(tmp_path / "keep.mcap", snaps[:5], truths[:5])   # a new, short run at the same path
    assert [p.name for p in run_parts(tmp_path / "keep.mcap")] == ["keep.mcap"]
    assert len(read_run(tmp_path / "keep.mcap").snapshots) == 5


def test_a_part_of_another_run_is_not_joined_and_a_clock_restart_adds_no_duration(tmp_path):
    """A stray ``run.002.mcap`` of another run beside a run is skipped with a note; log time that goes back (a
    simulator reset) does not count towards part_max_s."""
    import shutil

    snaps, truths = _cycles(30)
    _write(tmp_path / "a.mcap", snaps, truths, RunLogOptions(part_max_s=1.0))   # a, a.001, a.002
    _write(tmp_path / "b.mcap", snaps[:25], truths[:25], RunLogOptions(part_max_s=1.0))   # b, b.001, b.002 (5 cycles)
    shutil.copy(tmp_path / "a.002.mcap", tmp_path / "b.003.mcap")
    run = read_run(tmp_path / "b.mcap")
    assert len(run.snapshots) == 25 and run.notes == ["b.003.mcap belongs to another run: not read"]
    rng = np.random.default_rng(0)
    restarting = [make_snapshot(k, rng, t=0.1 * (k % 8)) for k in range(40)]   # 0.0-0.7 s, five times over
    with RunLogWriter(tmp_path / "r.mcap", options=RunLogOptions(part_max_s=1.5)) as w:
        for s in restarting:
            w.write_cycle(s, None)
    assert len(w.parts) == 3   # 3.5 s of log time in all: a new part after each 1.5 s


def test_run_log_options_out_of_range_are_refused_in_one_line(tmp_path):
    for bad in (RunLogOptions(part_max_bytes=-1), RunLogOptions(part_max_s=float("nan")), RunLogOptions(keep_parts=-2),
                RunLogOptions(flush_interval_s=0)):
        with pytest.raises(ValueError, match="^run log: ") as err:
            RunLogWriter(tmp_path / "x.mcap", options=bad)
        assert "\n" not in str(err.value)


def test_replay_plays_every_part_of_a_rotated_log(tmp_path):
    from webui.replay import build_replay

    snaps, truths = _cycles(30)
    _write(tmp_path / "run.mcap", snaps, truths, RunLogOptions(part_max_s=1.0))
    server, dashboard, player = build_replay(str(tmp_path / "run.mcap"), port=0)
    try:
        assert len(player.cycles) == 30 and [p.name for p in player.parts] == ["run.mcap", "run.001.mcap", "run.002.mcap"]
        assert [c.snapshot.t for c in player.cycles] == [s.t for s in snaps]
    finally:
        player.close()
        dashboard.close()
        server.stop()


def test_a_detections_target_name_is_logged_and_read_back_and_one_target_logs_keep_their_format():
    from hsr_bridge.runlog._format import detection_from_json, detection_to_json

    named = Detection("target", (1.0, 2.0, 5.0, 8.0), 0.9, (1.0, 0.0, 0.8), target="keys")
    assert detection_from_json(json.loads(json.dumps(detection_to_json(named)))) == named
    unnamed = Detection("target", (1.0, 2.0, 5.0, 8.0), 0.9, None)
    assert "target" not in detection_to_json(unnamed)  # the record a one-target run always wrote
    assert detection_from_json(detection_to_json(unnamed)) == unnamed
