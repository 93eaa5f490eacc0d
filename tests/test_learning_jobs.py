"""Learning jobs on the real skills: roll-outs, the task-energy tank, executors (pool and a
local Ray give the same results), bad input before any roll-out, checkpoints and a resume after
a real SIGKILL of `reconcell learn`."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from core.learning.cost import eq11_cost
from core.learning.executors import PoolExecutor, RayExecutor
from core.learning.job import JobConfig, LearningJob
from core.learning.rollout import RolloutSpec, run_rollout
from core.learning.space import LearningInputError
from core.learning.store import LearningStore

ROOT = Path(__file__).resolve().parents[1]


def test_unstable_or_crashing_rollout_is_a_failed_rollout():
    r = run_rollout(RolloutSpec("insertion", {"a_rz": 0.5}, extra={"unstable": True}))
    assert r["outcome"] == "failed" and "instability" in r["failure_reason"]
    assert eq11_cost(r, 30.0) >= 1.0  # Φ = 1
    r = run_rollout(RolloutSpec("insertion", {}, extra={"raise": "boom"}))
    assert r["outcome"] == "failed" and "boom" in r["failure_reason"]
    assert eq11_cost(r, 30.0) == pytest.approx(2.0)


def test_each_rollout_has_its_own_sensor_noise_and_its_seed_reproduces_it(tmp_path):
    """A roll-out's sensor noise comes from its own seed (not seed 0 for every roll-out): two
    seeds, two sensed force histories; the same seed, the same one exactly."""
    from core.learning.rollout import rollout_sensor_seed
    a = run_rollout(RolloutSpec("insertion", {"t_max": 0.5}, seed=1))
    b = run_rollout(RolloutSpec("insertion", {"t_max": 0.5}, seed=2))
    c = run_rollout(RolloutSpec("insertion", {"t_max": 0.5}, seed=1))
    assert a["sensor_seed"] == rollout_sensor_seed(RolloutSpec("insertion", {}, seed=1)) != b["sensor_seed"]
    assert a["max_force"] != b["max_force"] and a["max_force"] == c["max_force"]
    assert {k: a[k] for k in ("outcome", "d_mean", "max_force", "max_force_filtered", "sim_time")} == \
        {k: c[k] for k in ("outcome", "d_mean", "max_force", "max_force_filtered", "sim_time")}
    # a job's roll-outs: seeds from (job seed, update, k), so no two share their noise
    cfg = JobConfig("insertion", ["a_rz"], updates=1, rollouts=4, seed=3)
    job = LearningJob(LearningStore(f"sqlite:///{tmp_path}/l.db"), "j", cfg, cfg.validate())
    seeds = [rollout_sensor_seed(s) for s in job.specs(job.opt.ask())]
    assert len(set(seeds)) == 4


def test_task_energy_tank_decides_levering():
    ok = run_rollout(RolloutSpec("levering", {}, tank_e0=2.0))
    assert ok["outcome"] == "succeeded"
    used = 2.0 - ok["tank_final"]
    assert 0.5 < used < 2.0  # the controller's net work over the run, J
    low = run_rollout(RolloutSpec("levering", {}, tank_e0=0.4))
    assert low["outcome"] == "failed" and low["failure_reason"] == "tanks_empty"
    assert low["tank_final"] >= low["tank_eps"] - 1e-9  # never below ε


def test_bad_input_before_any_rollout(tmp_path):
    store = LearningStore(f"sqlite:///{tmp_path}/l.db")
    with pytest.raises(LearningInputError, match="rollouts: K must be"):
        LearningJob.create(JobConfig("insertion", ["a_x"], rollouts=1), store)
    with pytest.raises(LearningInputError, match="no parameter 'nope'"):
        LearningJob.create(JobConfig("insertion", ["nope"]), store)
    with pytest.raises(LearningInputError, match="(?s)fixed: .*a_rz"):
        LearningJob.create(JobConfig("insertion", ["a_x"], fixed={"a_rz": 99}), store)
    with pytest.raises(LearningInputError, match="failure_distance: 'last' is not one of mean, final"):
        LearningJob.create(JobConfig("insertion", ["a_x"], failure_distance="last"), store)
    assert store.jobs() == []  # nothing recorded


def test_cli_unreachable_ray_one_message_before_any_rollout(tmp_path):
    # in a subprocess: a failed Ray Client connection leaves gRPC threads behind in its process
    db = f"sqlite:///{tmp_path}/l.db"
    out = subprocess.run([sys.executable, "-m", "server.cli", "learn", "insertion", "--params", "a_x", "--executor",
                          "ray", "--address", "ray://127.0.0.1:9", "--db", db], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 2
    assert "reconcell: executor: cannot reach Ray at ray://127.0.0.1:9" in out.stderr
    assert "learning job" not in out.stderr  # no job was started
    assert LearningStore(db).jobs() == []


def _levering_job(store, **kw):
    cfg = JobConfig("levering", ["E_tank0"], algorithm="cmaes", updates=1, rollouts=2, seed=11,
                    fixed={"E_tank0": 1.5}, **kw)
    return LearningJob.create(cfg, store, check_executor=False)


def test_pool_and_ray_give_the_same_results(tmp_path):
    store = LearningStore(f"sqlite:///{tmp_path}/l.db")
    one = _levering_job(store)
    ex1 = PoolExecutor(1)
    s1 = one.run(executor=ex1)
    two = _levering_job(store)
    ex2 = PoolExecutor(2)
    try:
        s2 = two.run(executor=ex2)
    finally:
        ex2.close()
    ray = _levering_job(store, executor="ray")
    exr = RayExecutor(2)  # a local Ray with num_cpus = 2
    try:
        sr = ray.run(executor=exr)
    finally:
        exr.close()
    costs = [s["history"][0]["costs"] for s in (s1, s2, sr)]
    assert costs[0] == costs[1] == costs[2]
    assert any(c < 32.0 for c in costs[0])  # at least one roll-out succeeded: E left, J
    rolls = [store.updates(j.id)[0].rollouts for j in (one, two, ray)]
    assert [r["t_exe"] for r in rolls[0]] == [r["t_exe"] for r in rolls[2]]


def _cli(db, *extra):
    return [sys.executable, "-m", "server.cli", "learn", "levering", "--params", "E_tank0,f_d", "--algorithm", "pibb",
            "--updates", "4", "--rollouts", "2", "--workers", "1", "--seed", "5", "--param", "E_tank0=2",
            "--db", db, "--no-progress", "--json", *extra]


def test_sigkill_then_resume_matches_an_uninterrupted_job(tmp_path):
    db = f"sqlite:///{tmp_path}/l.db"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(_cli(db), cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    store = LearningStore(db)
    deadline = time.monotonic() + 240
    jid = None
    while time.monotonic() < deadline:  # kill it once the first checkpoint is in
        jobs = store.jobs()
        if jobs and jobs[0].updates_done >= 1:
            jid = jobs[0].id
            break
        time.sleep(0.05)
    assert jid is not None, proc.communicate(timeout=5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done_at_kill = store.job(jid).updates_done
    assert 1 <= done_at_kill < 4 and store.job(jid).status == "running"
    png = tmp_path / "curve.png"
    out = subprocess.run(_cli(db, "--resume", jid, "--plot", str(png)), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert store.job(jid).status == "done" and store.job(jid).updates_done == 4
    assert png.stat().st_size > 10_000  # the learning curve
    resumed = [u.costs for u in store.updates(jid)]
    # the same job, uninterrupted, in this process
    ref = LearningJob.create(JobConfig(**store.job(jid).config), store, check_executor=False)
    ref.run(executor=PoolExecutor(1))
    assert [u.costs for u in store.updates(ref.id)] == resumed
    assert np.allclose(store.updates(ref.id)[-1].mean, store.updates(jid)[-1].mean)


def test_should_stop_cancels_after_the_update_in_flight_and_resumes(tmp_path):
    store = LearningStore(f"sqlite:///{tmp_path}/l.db")
    cfg = JobConfig("levering", ["E_tank0"], algorithm="pibb", updates=2, rollouts=2, seed=3, fixed={"E_tank0": 2.0})
    job = LearningJob.create(cfg, store, check_executor=False)
    seen = []
    s = job.run(seen.append, should_stop=lambda: job.updates_done >= 1, executor=PoolExecutor(1))
    assert s["status"] == "cancelled" and s["updates_done"] == 1
    assert [p.rollouts_done for p in seen if p.update == 0][1:3] == [1, 2]  # progress after each roll-out
    assert seen[-1].status == "cancelled" and seen[-1].best_cost is not None
    again = LearningJob.resume(store, job.id)
    assert again.updates_done == 1 and again.history == job.history
    assert again.run(executor=PoolExecutor(1))["status"] == "done"
    assert [u.update for u in store.updates(job.id)] == [0, 1]


def test_a_dying_worker_fails_its_rollout_only():
    specs = [RolloutSpec("insertion", {}, k=0, extra={"raise": "a"}), RolloutSpec("insertion", {}, k=1, extra={"exit": True}),
             RolloutSpec("insertion", {}, k=2, extra={"raise": "c"})]
    ex = PoolExecutor(2)
    try:
        res = ex.map(specs)
    finally:
        ex.close()
    assert [r["k"] for r in res] == [0, 1, 2]
    assert "worker process died" in res[1]["failure_reason"]
    assert "RuntimeError: a" in res[0]["failure_reason"] and "RuntimeError: c" in res[2]["failure_reason"]


def test_pibb_lowers_the_task_energy_of_levering(tmp_path):
    """PI^BB on a skill, short: from E_tank(0) = 5 J (levering uses ≈ 1.2 J) the energy left falls."""
    store = LearningStore(f"sqlite:///{tmp_path}/l.db")
    cfg = JobConfig("levering", ["E_tank0"], algorithm="pibb", updates=3, rollouts=4, seed=2,
                    fixed={"E_tank0": 5.0}, sd0_frac=0.05)
    job = LearningJob.create(cfg, store, check_executor=False)
    s = job.run(executor=PoolExecutor(2))
    means = [h["mean"][0] for h in s["history"]]
    assert means[-1] < 5.0 - 1.0  # J: moved towards what the task needs
    assert s["best_cost"] < 5.0 - 1.0 - 1.0  # a roll-out left less than 2 J (from ≈ 3.8 J at the start)
    rolls = [r for u in store.updates(job.id) for r in u.rollouts]
    assert all(r["tank_e0"] >= 0.0 for r in rolls)  # inside the box, eq. 10
