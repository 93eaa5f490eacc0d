"""A run's telemetry capture holds exactly the run's ticks, however the harvests fall."""

import numpy as np

from server.capture import RunCapture

DT = 1e-3


class _Ring:
    """The cell's telemetry ring as the capture sees it: the newest ``n`` rows."""

    def __init__(self, t_now: float):
        self.t = np.round(np.arange(0.0, t_now + DT / 2, DT), 9)

    def last(self, n: int) -> dict[str, np.ndarray]:
        t = self.t[-n:]
        return {"t": t, "x": np.sin(t)}


def test_a_harvest_past_the_end_is_clipped_to_the_run():
    # the run ran 1.381 … 1.881 s; the monitor's periodic harvest at 1.982 s read the hold ticks
    # after it before the end event arrived (the CI failure of test_run_whole_life)
    cap = RunCapture(t_start=1.30, dt=DT)
    cap.harvest(_Ring(1.60), 1.60)
    cap.harvest(_Ring(1.982), 1.982)
    cap.harvest(_Ring(2.00), 2.00, t_end=1.881)
    cap.clip(t_start=1.381, t_end=1.881)
    t = cap.arrays()["t"]
    assert t[0] == np.float64(1.381) and t[-1] == np.float64(1.881)
    assert len(t) == 501 and np.allclose(np.diff(t), DT)
    assert cap.t_start == 1.381


def test_clip_without_bounds_keeps_everything():
    cap = RunCapture(t_start=0.0, dt=DT)
    cap.harvest(_Ring(0.2), 0.2)
    n = len(cap.arrays()["t"])
    cap.clip()
    assert len(cap.arrays()["t"]) == n == 200
