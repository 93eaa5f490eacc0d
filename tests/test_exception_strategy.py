"""Strategies from corrections: LWR over time-normalised trajectories, queried with the continuous
context; novel or unrelated contexts go to the operator."""

import numpy as np
import pytest

from core.exceptions.correction import time_normalise
from core.exceptions.strategy import (Demonstration, ExceptionContext, LWRParams, class_axis, class_sign,
                                     classifier_offset_base, propose)
from loop_support import context, correction


def _demos():
    # the fixture offset −4 mm / −6 mm in x: the operator moves the peg −4 / −6 mm in x
    return [Demonstration(1, context(-0.004), correction(-0.004, duration=2.0)),
            Demonstration(2, context(-0.006), correction(-0.006, duration=3.0))]


def test_minus4_and_minus6_give_minus5():
    st = propose(context(-0.005), _demos())
    assert st is not None and st.correction_ids == (1, 2)
    assert st.lateral_displacement_base[0] == pytest.approx(-0.005, abs=2e-5)
    assert abs(st.lateral_displacement_base[1]) < 1e-6 and st.lateral_displacement_base[2] == 0.0
    _, a = time_normalise(_demos()[0].samples)
    _, b = time_normalise(_demos()[1].samples)
    assert np.abs(st.p_rel_base - (a + b) / 2).max() < 2e-5  # the whole motion, at every phase
    assert st.duration == pytest.approx(2.5, abs=0.01)
    assert st.resume_s == pytest.approx(0.08, abs=1e-4)
    assert st.weights[0] == pytest.approx(0.5, abs=1e-6)
    assert st.retrace_share == pytest.approx(0.3, abs=0.01)


def test_the_continuous_estimate_matters_not_only_the_leaf_label():
    # the classifier's leaf may say x-4 for a 5 mm offset (as in the paper): the continuous
    # magnitude estimate and the features still place it between the two demonstrations
    q = context(-0.0047)
    q = ExceptionContext(("x", "x-", "x-4"), q.magnitude_m, q.ft_features)
    st = propose(q, _demos())
    assert st.lateral_displacement_base[0] == pytest.approx(-0.0047, abs=5e-5)  # −4.71 mm


def test_noisy_features_still_interpolate():
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(20):
        st = propose(context(-0.005, feature_noise=2e-4, rng=rng), _demos())
        errs.append(abs(st.lateral_displacement_base[0] + 0.005))
    assert max(errs) < 5e-4  # 0.2 mm feature noise moves the answer by < 0.5 mm


def test_one_demonstration_is_reused_as_it_is():
    demos = _demos()[1:]
    st = propose(context(-0.006), demos)
    _, b = time_normalise(demos[0].samples)
    assert np.abs(st.p_rel_base - b).max() < 1e-12
    assert st.lateral_displacement_base[0] == pytest.approx(-0.006, abs=1e-9)


def test_no_strategy_for_novel_unrelated_or_far_contexts():
    assert propose(context(-0.005, novel=True), _demos()) is None  # only known kinds demonstrated
    assert propose(ExceptionContext(("unclassified",), 0.0, novel=True), _demos()) is None
    assert propose(context(-0.005, label=("y", "y+", "y+5")), _demos()) is None
    assert propose(context(-0.005), []) is None
    assert propose(context(-0.030), _demos()) is None  # 24 mm beyond the nearest demonstration


def test_magnitude_only_contexts():
    demos = [Demonstration(i, ExceptionContext(("x", "x-", "x-4"), m), correction(-m))
             for i, m in ((1, 0.004), (2, 0.006))]
    st = propose(ExceptionContext(("x", "x-"), 0.005), demos)
    assert st.lateral_displacement_base[0] == pytest.approx(-0.005, abs=2e-5)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="label_path"):
        ExceptionContext((), 0.001)
    with pytest.raises(ValueError, match="magnitude_m"):
        ExceptionContext(("x",), float("nan"))
    with pytest.raises(ValueError, match="bandwidth"):
        LWRParams(bandwidth=0.0)
    assert ExceptionContext.from_label("x / x- / x-6", 0.006).level2 == "x-"


def test_near_duplicate_demonstrations_do_not_extrapolate_the_hand_s_scatter():
    # two corrections of the same −6 mm context: estimates 0.05 mm apart, the hand 0.4 mm apart
    demos = [Demonstration(1, context(-0.00600), correction(-0.0062)),
             Demonstration(2, context(-0.00605), correction(-0.0058))]
    st = propose(context(-0.005), demos)
    # an unpenalised slope would say −6.0 + 20 · 0.4 mm here; the local mean is what is known
    assert -0.00625 < st.lateral_displacement_base[0] < -0.00575


def test_corrections_line_up_where_they_left_the_path():
    # the same motion in space, retracing for 20 % and for 50 % of the time
    demos = [Demonstration(1, context(-0.006), correction(-0.006, retrace_share=0.2)),
             Demonstration(2, context(-0.00601), correction(-0.006, retrace_share=0.5))]
    st = propose(context(-0.006), demos)
    _, dense = time_normalise(correction(-0.006), 2000)  # the shared path, densely

    def off_path(traj):
        return max(np.min(np.linalg.norm(dense - q, axis=1)) for q in traj)

    assert off_path(st.p_rel_base) < 2e-5  # the strategy stays on the demonstrated path (5 µm)
    # a plain average over normalised time cuts the corner between retrace and correction
    _, a = time_normalise(demos[0].samples)
    _, b = time_normalise(demos[1].samples)
    assert off_path((a + b) / 2) > 2e-4  # 0.26 mm


def test_the_end_is_interpolated_in_the_fault_s_frame():
    """Each demonstration stopped somewhere else relative to its target (the search wanders
    ~1 mm); its correction ended on the hole. The strategy's end is the hole's interpolated place
    relative to the target (−5 mm), and the played-back motion ends there whatever this stop's
    wander, starting where the tool is."""
    from core.exceptions.strategy import anchored_trajectory
    # hole at −4 / −6 mm from the target; the stops 0.8 mm and −0.5 mm (x) off the target, so the
    # corrections moved by −4.8 and −5.5 mm
    demos = [Demonstration(1, context(-0.004), correction(-0.0048), stop_offset_base=np.array([0.0008, 0.0, 0.0])),
             Demonstration(2, context(-0.006), correction(-0.0055), stop_offset_base=np.array([-0.0005, 0.0, 0.0]))]
    st = propose(context(-0.005), demos)
    np.testing.assert_allclose(st.end_rel_target_base[:2], [-0.005, 0.0], atol=2e-5)
    p_target = np.array([0.5, 0.1, 0.2])
    p_exc = p_target + [0.0007, -0.0003, 0.001]  # this stop wandered elsewhere again
    traj = anchored_trajectory(st, p_exc, p_target)
    np.testing.assert_allclose(traj[0], st.p_rel_base[0], atol=1e-12)  # starts at the tool
    np.testing.assert_allclose((p_exc + traj[-1])[:2], (p_target[:2] + [-0.005, 0.0]), atol=2e-5)
    assert traj[-1, 2] == pytest.approx(st.p_rel_base[-1, 2])  # the height stays the demonstrations'
    # without the stop offsets the end is not known in the target's frame: the motion as learnt
    plain = propose(context(-0.005), [Demonstration(d.correction_id, d.context, d.samples) for d in demos])
    assert plain.end_rel_target_base is None
    np.testing.assert_allclose(anchored_trajectory(plain, p_exc, p_target), plain.p_rel_base)


def test_misleading_features_move_neither_the_weights_much_nor_the_answer():
    """F/T features that disagree with the magnitude (here: swapped between the two contexts)
    only enter the kernel, with weight feature_weight: −4 and −6 mm still give −5 mm."""
    a, b = context(-0.004), context(-0.006)
    demos = [Demonstration(1, ExceptionContext(a.label_path, a.magnitude_m, b.ft_features), correction(-0.004)),
             Demonstration(2, ExceptionContext(b.label_path, b.magnitude_m, a.ft_features), correction(-0.006))]
    q = context(-0.005)
    q = ExceptionContext(q.label_path, q.magnitude_m, a.ft_features)  # features like the −4 mm one
    st = propose(q, demos)
    assert st.lateral_displacement_base[0] == pytest.approx(-0.005, abs=2e-5)
    assert max(st.weights) < 0.62  # the features tip the weights a little, not to one side


def test_a_demonstration_filed_under_the_wrong_direction_is_left_out():
    """An x− context whose correction moved the tool along +y (the classifier got the direction
    wrong) does not pull the x− strategy across."""
    demos = _demos() + [Demonstration(3, context(-0.0050), correction(0.0, dy=0.003))]
    st = propose(context(-0.005), demos)
    assert st.correction_ids == (1, 2)
    assert st.lateral_displacement_base[0] == pytest.approx(-0.005, abs=2e-5)
    # nor does one that moved against its class (+x for x−)
    st = propose(context(-0.005), _demos() + [Demonstration(4, context(-0.0051), correction(0.002))])
    assert st.correction_ids == (1, 2)
    # judged by the goal relative to the target when the stop offset is known
    d = Demonstration(5, context(-0.005), correction(-0.0001), stop_offset_base=np.array([-0.0049, 0.0, 0.0]))
    assert propose(context(-0.005), [d]).correction_ids == (5,)


def test_across_the_class_axis_the_end_is_not_extrapolated_along_the_magnitude():
    """A residual demonstration whose goal lies 0.5 mm across (its attempt aimed off across) and
    a first one on the axis: for a query far along the axis, the end's across component stays
    between theirs (kernel mean), while along the axis it is still interpolated/extrapolated."""
    off = np.array([0.0, 0.0, 0.0])
    demos = [Demonstration(1, context(-0.0045), correction(-0.004), stop_offset_base=off),
             Demonstration(2, context(-0.003), correction(-0.0014, dy=-0.0005), stop_offset_base=off)]
    st = propose(context(-0.008), demos)
    assert -0.0005 <= st.end_rel_target_base[1] <= 0.0  # a linear fit in m would say +0.6 mm
    assert st.end_rel_target_base[0] < -0.006  # along x the line through both goes on


def test_one_demonstration_aims_a_larger_fault_as_far_as_its_magnitude():
    """The magnitude prior (LWRParams.magnitude_prior): one x− correction that found the hole
    4.1 mm from its target (context −4 mm, stop 0.6 mm off) aims a −8 mm fault 8.1 mm along −x
    (the demonstration's residual 0.1 mm kept), across the axis unchanged; without the prior it
    is reused as it is (−4.1 mm). Two demonstrations still interpolate (−5 mm test above)."""
    d = Demonstration(1, context(-0.004), correction(-0.0047, dy=0.0002), stop_offset_base=np.array([0.0006, 0.0, 0.0]))
    end_demo = propose(context(-0.004), [d]).end_rel_target_base
    np.testing.assert_allclose(end_demo[:2], [-0.0041, 0.0002], atol=2e-5)
    st = propose(context(-0.008), [d])
    np.testing.assert_allclose(st.end_rel_target_base[:2], [-0.0081, 0.0002], atol=2e-5)
    off = propose(context(-0.008), [d], LWRParams(magnitude_prior=False))
    np.testing.assert_allclose(off.end_rel_target_base[:2], end_demo[:2], atol=1e-12)
    # a y+ class: the prior's sign follows the class
    dy = Demonstration(2, context(0.003, label=("y", "y+", "y+3")), correction(0.0, dy=0.003), stop_offset_base=np.zeros(3))
    st_y = propose(context(0.006, label=("y", "y+", "y+6")), [dy])
    assert st_y.end_rel_target_base[1] == pytest.approx(end_y := propose(context(0.003, label=("y", "y+", "y+3")), [dy])
                                                        .end_rel_target_base[1] + 0.003, abs=2e-5), end_y


def test_a_novel_kind_is_learnt_from_its_own_demonstrations_only():
    """A novel context draws on the corrections of novel contexts of its class — here the part
    held 1.5 mm off across, which the classifier's magnitude does not include and the operator's
    corrections do — and a known context never on those."""
    novel = [Demonstration(7, context(-0.004, novel=True), correction(-0.004, dy=0.0015), stop_offset_base=np.zeros(3)),
             Demonstration(8, context(-0.006, novel=True), correction(-0.006, dy=0.0015), stop_offset_base=np.zeros(3))]
    st = propose(context(-0.005, novel=True), _demos() + novel)
    assert st.correction_ids == (7, 8)
    np.testing.assert_allclose(st.end_rel_target_base[:2], [-0.005, 0.0015], atol=1e-4)
    assert propose(context(-0.005), _demos() + novel).correction_ids == (1, 2)
    assert propose(context(-0.005), novel) is None


def test_the_classifiers_own_offset_is_sign_times_magnitude_along_its_axis():
    np.testing.assert_allclose(classifier_offset_base("x-", 0.006), [-0.006, 0.0])
    np.testing.assert_allclose(classifier_offset_base("y+", 0.004), [0.0, 0.004])
    assert class_axis("y-") == 1 and class_sign("y-") == -1.0 and class_sign("x+") == 1.0
    assert classifier_offset_base("grasp", 0.003) is None and classifier_offset_base("unclassified", 0.0) is None
