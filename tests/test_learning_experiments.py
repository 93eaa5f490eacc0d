"""The learning experiments' bookkeeping on synthetic data (the experiments themselves take
minutes; `reconcell experiment NAME` runs them), and eq. 11 / the task-energy cost."""

import math

import pytest

from core.experiments.learning_insertion import summarise as summarise_learning
from core.experiments.transfer import between_repeat_variance, convergence_update, settled_update
from core.learning.cost import energy_cost, eq11_cost


def test_eq11_cost():
    assert eq11_cost({"outcome": "succeeded", "t_exe": 6.0, "d_mean": 0.01}, 15.0) == pytest.approx(0.4)
    f = eq11_cost({"outcome": "failed", "t_exe": 15.0, "d_mean": 0.02}, 15.0)
    assert f == pytest.approx(1.0 + math.exp(0.02))
    assert eq11_cost({"outcome": "failed", "t_exe": None, "d_mean": None}, 15.0) == pytest.approx(2.0)
    assert eq11_cost({"outcome": "succeeded", "t_exe": 99.0}, 15.0) == pytest.approx(1.0)  # capped at t_max


def test_eq11_cost_from_where_a_failed_run_ended():
    """distance="final": a peg jammed 22 mm down (18 mm left) costs less than one that never
    entered (40 mm left), whatever their means over the approach say; a success is unchanged."""
    rim = {"outcome": "failed", "t_exe": 15.0, "d_mean": 0.076, "d_final": 0.040}
    jammed = {"outcome": "failed", "t_exe": 7.2, "d_mean": 0.080, "d_final": 0.018}
    assert eq11_cost(jammed, 15.0) > eq11_cost(rim, 15.0)  # the mean ranks them the wrong way
    assert eq11_cost(jammed, 15.0, "final") == pytest.approx(1.0 + math.exp(0.018))
    assert eq11_cost(jammed, 15.0, "final") < eq11_cost(rim, 15.0, "final")
    ok = {"outcome": "succeeded", "t_exe": 6.0, "d_mean": 0.05, "d_final": 0.0}
    assert eq11_cost(ok, 15.0, "final") == eq11_cost(ok, 15.0) == pytest.approx(0.4)


def test_energy_cost_penalises_failure_above_every_success():
    assert energy_cost({"outcome": "succeeded", "tank_final": 0.3}, 1.5, 32.0) == pytest.approx(0.3)
    low = energy_cost({"outcome": "failed", "tank_final": 0.05}, 0.5, 32.0)
    high = energy_cost({"outcome": "failed", "tank_final": 0.05}, 5.0, 32.0)
    assert low > high > 32.0  # more energy is the way out of a failure


def _rep(costs, t_ins_final, ok=True, repeat=0):
    ev = [{"t_insert": t_ins_final if ok else None, "outcome": "succeeded" if ok else "failed", "cost": 0.5}] * 2
    return {"costs": costs, "insertion_costs": costs, "success": [[ok] * len(c) for c in costs], "eval": ev,
            "repeat": repeat, "mean": {}}


def test_learning_summary_and_speed_up():
    runs = {"A_bt": [_rep([[0.9, 0.7], [0.5, 0.5]], 2.0), _rep([[0.8, 0.8], [0.6, 0.4]], 4.0, repeat=1)],
            "A_fsm": [_rep([[1.5, 0.9], [0.9, 0.7]], 6.0), _rep([[1.2, 1.2], [0.8, 0.8]], 6.5, repeat=1)]}
    s = summarise_learning(runs)
    assert s["A_bt"]["cost_mean"] == pytest.approx([0.8, 0.5])
    assert s["A_bt_faster_final"] == pytest.approx(1 - 3.0 / 6.25)  # 3 s vs 6.25 s, paired by repeat
    assert s["A_bt_vs_fsm"]["t_insert"]["n"] == 2 and s["A_bt_vs_fsm"]["t_insert"]["t_p"] is not None
    assert convergence_update([1.4, 1.1, 0.9, 0.8]) == 3
    assert convergence_update([1.4, 1.1]) is None


def test_fine_tuning_settles_where_the_cost_stops_falling_and_its_variance_is_across_repeats():
    # every update succeeds (J < 1) but the time still falls until update 3, then stays within 10 %
    assert settled_update([0.9, 0.6, 0.41, 0.40, 0.42, 0.39]) == 3
    assert settled_update([0.9, 0.6, 0.41, 0.40, 0.42, 0.39], tol=0.01) == 6
    assert settled_update([0.5, 0.5, 0.5]) == 1
    assert settled_update([0.5, 0.5, 0.9, 0.5, 0.5]) == 4  # a late excursion resets it
    reps = [{"cost_mean": [1.0, 0.4, 0.4]}, {"cost_mean": [0.6, 0.4, 0.2]}]
    assert between_repeat_variance(reps) == pytest.approx((0.08 + 0.0 + 0.02) / 3)
    assert between_repeat_variance(reps[:1]) is None


def test_transfer_summary_and_report_from_synthetic_runs():
    from core.experiments import transfer as tr

    zero = {f"{o}_{m}": {"runs": 4, "succeeded": 3 if m == "bt" else 1, "ci95": [0, 1],
                         "t_exe": {"mean": 9.0}, "t_insert": {"mean": 4.0}, "failures": ["timeout"]}
            for o in tr.OBJECTS for m in tr.METHODS}
    fine = {f"{o}_{m}": [{"cost_mean": [1.2, 0.8, 0.5, 0.5] if m == "bt" else [1.3, 1.1, 0.9, 0.5],
                          "cost_sd_last": 0.1 if m == "bt" else 0.2, "converged_at": 2 if m == "bt" else None,
                          "mean": {}},
                         {"cost_mean": [1.2, 0.6, 0.5, 0.5] if m == "bt" else [1.3, 1.3, 0.5, 0.5],
                          "cost_sd_last": 0.1 if m == "bt" else 0.2, "converged_at": 2 if m == "bt" else 3, "mean": {}}]
            for o in tr.FINE_OBJECTS for m in tr.METHODS}
    s = tr.summarise(zero, fine)
    assert s["zero_shot_gain"] == pytest.approx(0.5)
    assert s["B"]["var_change"] == pytest.approx(-0.75)
    assert s["B"]["settled_at"] == {"bt": [3, 3], "fsm": [4, 3]}
    assert s["B"]["settled_faster"] == pytest.approx(1 - 3 / 3.5)
    assert s["B"]["between_var_change"] == pytest.approx((0.02 / 4) / ((0.02 + 0.08) / 4) - 1)
    pol = {m: {"mean": {"a_x": 1.0}} for m in tr.METHODS}
    d = {"policies": pol, "zero_shot": zero, "fine_tuning": fine, "summary": s,
         "timing": {"wall_time_s": 1.0, "rollouts": 10, "sim_time_s": 5.0, "workers": 2},
         "sizes": {"zero_shot_runs": 4, "updates": 2, "rollouts": 6, "repeats": 1}}
    md = "\n".join(tr._md(d))
    assert "+50.0 points" in md and "not within the run" in md
    assert "| B | 3.00 / 3.50 | +14.3 % |" in md


def test_learning_report_from_synthetic_runs(tmp_path):
    from core.experiments import learning_insertion as li

    runs = {f"{o}_{m}": [_rep([[0.9, 0.7], [0.5, 0.5]], 2.0 if m == "bt" else 4.0)] for o in li.OBJECTS for m in li.METHODS}
    d = {"runs": runs, "summary": summarise_learning(runs),
         "sizes": {"repeats": 1, "updates": 2, "rollouts": 2, "params": li.PARAMS, "sd0_frac": 0.05, "start": li.START},
         "timing": {"wall_time_s": 1.0, "rollouts": 4, "sim_time_s": 5.0, "workers": 2}}
    li._plot(d, tmp_path / "c.png")
    md = "\n".join(li._md(d))
    assert (tmp_path / "c.png").stat().st_size > 5000
    assert "+50.0 %" in md and "52.9 %" in md


def test_learning_report_says_why_an_object_does_not_reproduce_the_paper(tmp_path):
    import json

    from core.experiments import learning_insertion as li

    start = {"start_success": 0.9, "start_t_insert": {"mean": 2.4}}
    s = {"C_bt": {**start, "start_to_learned": {"t_insert_both_succeed": {"mean_diff": -0.1}}},
         "C_fsm": {**start, "start_t_insert": {"mean": 3.0},
                   "start_to_learned": {"t_insert_both_succeed": {"mean_diff": -0.6}}},
         "C_bt_vs_fsm": {"t_insert": {"t_p": 0.4}}, "C_bt_faster_final": 0.03, "C_bt_faster_start": 0.2,
         "A_bt_vs_fsm": {"t_insert": {"t_p": 0.01}}, "A_bt_faster_final": 0.4}
    text = " ".join(li._not_reproduced(s))
    assert "C: the paper's 45.6 % is not reproduced" in text and "A:" not in text
    assert "already 20.0 % shorter" in text and "by 0.60 s and the BT's by 0.10 s" in text
    assert "advantage is in the start" in text
    s["C_bt"]["start_to_learned"]["t_insert_both_succeed"]["mean_diff"] = -0.9  # the BT gained more: no such claim
    assert "advantage is in the start" not in " ".join(li._not_reproduced(s))
    cc = tmp_path / "cc.json"
    cc.write_text(json.dumps({"rows": [{"clearance_mm": 0.025, "timestep_ms": 1.0, "overlap_of_clearance": 0.61}]}))
    assert "by 61 % of that gap" in li._clearance_tried(cc)


def test_transfer_quotes_b_nominal_time_from_insertion_objects_and_seeds_each_zero_shot_run(tmp_path):
    """B's nominal time is read from insertion-objects' JSON (it changed with joint friction:
    a quoted figure went stale); each zero-shot run has its own sensor seed, BT and FSM paired."""
    import json

    from core.experiments import transfer as tr
    from core.learning.rollout import rollout_sensor_seed

    src = tmp_path / "io.json"
    src.write_text(json.dumps({"trials": [{"label": "B:nominal", "outcome": "succeeded", "t_exe": 20.48, "t_max": 30.0}]}))
    assert "takes 20.5 s of its 30 s" in tr._b_nominal(src)
    assert "12.1" not in tr._b_nominal(tmp_path / "missing.json")
    pol = {"mean": {p: 1.0 for p in tr.PARAMS}, "sd": None}
    bt, fsm = tr.zero_shot_specs(pol, "B", "bt", 3), tr.zero_shot_specs(pol, "B", "fsm", 3)
    seeds = [rollout_sensor_seed(s) for s in bt]
    assert len(set(seeds)) == 3 and seeds == [rollout_sensor_seed(s) for s in fsm]
    assert rollout_sensor_seed(tr.zero_shot_specs(pol, "C", "bt", 1)[0]) not in seeds
