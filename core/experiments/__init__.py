"""Experiments that reproduce the papers' figures in simulation (SPEC §5). ``EXPERIMENTS[name]``
is a callable ``run(**kw) -> report dict`` that also writes reports/<name>.{md,json,png}."""


def _bt_vs_fsm(**kw):
    from core.experiments.bt_vs_fsm import run
    return run(**kw)


EXPERIMENTS = {"bt-vs-fsm": _bt_vs_fsm}
