"""reports/README.md and the README's results table: the experiment reports' headline figures
next to the papers', generated from reports/*.json (``reconcell experiment index``, and after
every experiment), so no figure is typed by hand and none goes stale.

Each known report has a :class:`Row`: where in the seed it comes from, what it does, and two
functions of its JSON giving (ours, the paper's), one long for reports/README.md and one short
for the README. A JSON file without a row (a report another experiment just added) is listed
with a link, never an error; a row whose JSON lacks a field says "(unreadable: …)" in its cell.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from core.experiments.text import fmt

HEADER = """# Experiment reports

Written by `reconcell experiment NAME [--trials N] [--workers W]` (code in core/experiments/,
seeds fixed there: the same code gives the same report). Each `NAME.md` puts the simulation's
figures next to the paper's, lists the simulation settings that matter (time step, solver,
friction, contact parameters, clearances) and says where and why the simulation does not
reproduce the paper; `NAME.json` holds the numbers per trial, the PNGs are the figures.
This index is generated from the JSON files (`reconcell experiment index`, and after every
experiment); `tests/test_docs_index.py` fails when it differs from them.

Object C's clearance is simulated at 0.05 mm instead of the paper's 0.025 mm (×2,
models/parts.py, models/CONTACT.md §4); insertion-objects, learning-insertion and transfer use object C.
"""


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def _bt(d: dict) -> tuple[str, str]:
    s = d["summary"]
    tc = s.get("time_change_completed")
    return (f"success BT {_pct(s['bt']['success_rate'])} vs FSM {_pct(s['fsm']['success_rate'])} "
            f"(McNemar p = {s['pairs']['mcnemar_p']:.2g}); time change on completed "
            f"{'–' if tc is None else f'{100 * tc:+.1f} %'}",
            "success 30 % vs 21 %; −8.9 % time")


def _objects(d: dict) -> tuple[str, str]:
    s = d["summary"]
    nom = {t["label"].split(":")[0]: t for t in d["trials"] if t["label"].endswith(":nominal")}
    return ("; ".join(f"{o}: nominal {nom[o]['outcome']} {fmt(nom[o]['t_exe'], '.1f')} s, "
                      f"random {s[o]['succeeded']}/{s[o]['trials']}" for o in s),
            "no per-object numbers (Fig. 5/6: transfer and fine-tuning)")


def _wiping(d: dict) -> tuple[str, str]:
    n = d["trials"][0]
    mae = n.get("motion_mae_mm") or []
    return (f"{n['outcome']}; motion MAE {' / '.join(fmt(v, '.1f') for v in mae)} mm; force MAE "
            f"{fmt(n.get('force_mae_shaped_filtered_N'))} N filtered ({fmt(n.get('force_mae_shaped_N'))} N raw); "
            f"S_t,i {fmt((n.get('tank_imp_range') or [None, None])[0])} … {fmt((n.get('tank_imp_range') or [None, None])[1])} J, "
            f"S_t,f {fmt((n.get('tank_frc_range') or [None, None])[0], '.2f')} … {fmt((n.get('tank_frc_range') or [None, None])[1], '.2f')} J",
            "MAE 9 / 8 / 4 mm; force MAE ≈ 2 N, RMSE ≈ 3 N; S_t,i < 32 J, S_t,f at 2 J")


def _constrained(d: dict) -> tuple[str, str]:
    s = d["summary"]
    n = d["trials"][0]
    # the skill's own verdict (sensed) and, where the report judges it, the true outcome beside it
    true = f", truly done {s['said_done_truly_done']}" if s.get("said_done_truly_done") is not None else ""
    return (f"nominal {n['outcome']}, max ‖ω‖ {fmt(n.get('w_norm_max'), '.3f')} rad/s; randomised "
            f"{s['succeeded']}/{s['trials']} said done{true} (pushed {s['pushed_succeeded']}/{s['pushed_trials']})",
            "one run, succeeded; ‖ω‖ ≈ 0 rad/s; continuous phase plot")


def _repeats(sz: dict) -> str:
    """How much of the planned learning ran: "3 repeats", or "0 of 10 repeats" for a partial run."""
    done = sz.get("repeats_done", sz["repeats"])
    return f"{done} repeats" if done == sz["repeats"] else f"{done} of {sz['repeats']} repeats"


def _faster(f) -> str:
    return "not run yet" if f is None else f"{100 * f:+.1f} %"


def _learning(d: dict) -> tuple[str, str]:
    s = d["summary"]
    parts = [f"{obj}: BT insertion phase faster {_faster(s.get(f'{obj}_bt_faster_final'))}" for obj in ("A", "C")]
    sz = d["sizes"]
    return (f"{'; '.join(parts)} ({_repeats(sz)} × {sz['updates']} updates × K = {sz['rollouts']})",
            "52.9 % (A) and 45.6 % (C) faster")


def _transfer(d: dict) -> tuple[str, str]:
    z = d["summary"]["zero_shot_success"]
    return (f"zero-shot success BT {_pct(z['bt'])} vs FSM {_pct(z['fsm'])} ({d['sizes']['zero_shot_runs']} runs per "
            f"object and method)", "+22.7 % success overall; B −33.3 % updates to converge, −49.4 % variance")


def _energy(d: dict) -> tuple[str, str]:
    parts = []
    for skill, s in d["skills"].items():
        a, c = s["arms"]["learned"], s["arms"]["constant"]
        parts.append(f"{skill}: E_tank(0) {s['learned_e0']:.2f} J, {a['succeeded']}/{a['trials']} succeed, "
                     f"{fmt(a['energy_left']['mean'])} J left (constant 24.5 J: {c['succeeded']}/{c['trials']}, "
                     f"{fmt(c['energy_left']['mean'])} J left)")
    return "; ".join(parts), "no numbers (Alg. 1 only)"


def _obj_name(d: dict, o: str) -> str:
    """An exception-context object's row name with its protocol (the cell's or the paper's)."""
    p = d["objects"][o].get("protocol")
    return f"{o.split('-')[0]} ({p}'s protocol)" if p == "paper" else f"{o.split('-')[0]} ({p})" if p else o


def _context(d: dict) -> tuple[str, str]:
    def acc(o, k):
        a = d["objects"][o]["sets"][k]["accuracy"]
        return " / ".join(f"{a[f'level{i}']:.2f}" for i in (1, 2, 3))
    objs = list(d["objects"])
    rest = "; ".join(f"{_obj_name(d, o)}, both: {acc(o, 'both')}" for o in objs[1:])
    return (f"{_obj_name(d, objs[0])}, both: {acc(objs[0], 'both')}; F/T only: {acc(objs[0], 'ft')}; vision only: "
            f"{acc(objs[0], 'vision')}" + (f"; {rest}" if rest else ""),
            "both 0.98 / 1.0 / 0.68; F/T only 0.92 / 0.95 / 0.61")


def _ring_acc(d: dict, k: str, cv: str = "cv10") -> str:
    a = d[cv][k]["accuracy"]
    return " / ".join(f"{a[f'level{i}']:.2f}" for i in (1, 2, 3))


def _ring(d: dict) -> tuple[str, str]:
    near = d.get("cv10_1_to_3mm")
    return (f"{d['n']} entries (±1–10 mm), 10-fold: both {_ring_acc(d, 'both')}; vision only "
            f"{_ring_acc(d, 'vision')}; F/T only {_ring_acc(d, 'ft')}"
            + (f"; the paper's 1–3 mm ({near['n']} entries): both {_ring_acc(d, 'both', 'cv10_1_to_3mm')}; vision only "
               f"{_ring_acc(d, 'vision', 'cv10_1_to_3mm')}; F/T only {_ring_acc(d, 'ft', 'cv10_1_to_3mm')}" if near else ""),
            "both 0.88 / 0.88 / 0.81; vision only 0.85 / 0.85 / 0.62; F/T only 0.81 / 0.77 / 0.77")


def _ring_short(d: dict) -> tuple[str, str]:
    near = d.get("cv10_1_to_3mm")
    return (f"both {_ring_acc(d, 'both')} (±1–10 mm)" + (f", {_ring_acc(d, 'both', 'cv10_1_to_3mm')} (the paper's "
                                                          f"1–3 mm)" if near else ""), "0.88 / 0.88 / 0.81")


def _generalisation(d: dict) -> tuple[str, str]:
    m = d["magnitude"]
    return (f"direction right {100 * d['direction_l2']:.0f} % of {d['held_out']} held-out ±5 mm cases; magnitude "
            f"RMSE x {m['rmse_x_mm']:.2f} mm, y {m['rmse_y_mm']:.2f} mm; unseen kinds flagged novel "
            f"{100 * d['novel_fraction']:.0f} % (false alarms {100 * d['false_novel_fraction_in_distribution']:.0f} %)"
            + (f"; on the paper's protocol direction right {100 * d['paper_protocol']['direction_l2']:.0f} %, RMSE x "
               f"{d['paper_protocol']['magnitude']['rmse_x_mm']:.2f} mm, y {d['paper_protocol']['magnitude']['rmse_y_mm']:.2f} mm"
               if d.get("paper_protocol") else ""),
            "direction right for all; RMSE x 1 mm, y 1.91 mm")


def _loop(d: dict) -> tuple[str, str]:
    return ("; ".join(f"{st['step']}: {st['status']} by {', '.join(str(b) for b in st['by'])}" for st in d["steps"]),
            "−6 mm corrected once, then alone; −5 mm by combining −6 and −4")


#: the exception campaign's baselines (server/loop_experiments.py ARMS), as the index names them
_BASELINES = {"retry": "retry", "search": "search only", "context": "classifier only"}


def _best_baseline(d: dict) -> str:
    """', best baseline: classifier only 40 %' — the baseline arm with the most resolved alone."""
    base = [(v["resolved_alone_last20"], _BASELINES[k.split("/")[0]]) for k, v in (d.get("arms") or {}).items()
            if k.split("/")[0] in _BASELINES and k.endswith("/expert")]
    if not base:
        return ""
    rate, name = max(base)
    return f", best baseline ({name}) {100 * rate:.0f} %"


def _campaign(d: dict) -> tuple[str, str]:
    return (f"{d['n']} faults{' (reduced)' if d['n'] < 50 else ''}, {d['no_exception']} without an exception; "
            f"resolved alone over the last "
            f"{d['n_last']}: full loop {100 * d['resolved_alone_last20']:.0f} %{_best_baseline(d)} "
            f"(goal ≥ 90 % over the last 20 of 50, ≥ 20 points above the best baseline)",
            "no campaign in the paper")


def _bt_short(d: dict) -> tuple[str, str]:
    s = d["summary"]
    tc = s.get("time_change_completed")
    return (f"success BT {_pct(s['bt']['success_rate'])} vs FSM {_pct(s['fsm']['success_rate'])}, time "
            f"{'–' if tc is None else f'{100 * tc:+.1f} %'}", "30 % vs 21 %, −8.9 %")


def _objects_short(d: dict) -> tuple[str, str]:
    s = d["summary"]
    nom = {t["label"].split(":")[0]: t for t in d["trials"] if t["label"].endswith(":nominal")}
    ok = sum(nom[o]["outcome"] == "succeeded" for o in s)
    return (f"nominal {ok}/{len(s)} ({' / '.join(fmt(nom[o]['t_exe'], '.1f') for o in s)} s); randomised "
            + ", ".join(f"{s[o]['succeeded']}/{s[o]['trials']}" for o in s), "no per-object numbers")


def _wiping_short(d: dict) -> tuple[str, str]:
    n = d["trials"][0]
    return (f"motion MAE {' / '.join(fmt(v, '.1f') for v in n.get('motion_mae_mm') or [])} mm; force MAE "
            f"{fmt(n.get('force_mae_shaped_filtered_N'))} N", "9 / 8 / 4 mm; ≈ 2 N")


def _constrained_short(d: dict) -> tuple[str, str]:
    s = d["summary"]
    true = f", {s['said_done_truly_done']} truly" if s.get("said_done_truly_done") is not None else ""
    return f"randomised {s['succeeded']}/{s['trials']} said done{true}", "one run, succeeded"


def _learning_short(d: dict) -> tuple[str, str]:
    s = d["summary"]
    def p(o):  # the paired t-test over the repeats
        tp = ((s.get(f"{o}_bt_vs_fsm") or {}).get("t_insert") or {}).get("t_p")
        return "" if tp is None else f" (t-test p = {tp:.2g})"
    return ("BT insertion phase faster: " + ", ".join(f"{o} {_faster(s.get(f'{o}_bt_faster_final'))}{p(o)}" for o in "AC")
            + f" ({_repeats(d['sizes'])})", "A 52.9 %, C 45.6 %")


def _transfer_short(d: dict) -> tuple[str, str]:
    z = d["summary"]["zero_shot_success"]
    return (f"zero-shot on B, C, D: BT {_pct(z['bt'])}, FSM {_pct(z['fsm'])} ({d['sizes']['zero_shot_runs']} runs each)",
            "+22.7 % success (BT over FSM)")


def _energy_short(d: dict) -> tuple[str, str]:
    return ("; ".join(f"{k}: E_tank(0) {s['learned_e0']:.2f} J, {s['arms']['learned']['succeeded']}/"
                      f"{s['arms']['learned']['trials']}" for k, s in d["skills"].items()), "Alg. 1 only")


def _context_short(d: dict) -> tuple[str, str]:
    """Object A, both modalities, on each protocol (the README's row; D and the rest in the report)."""
    def acc(o):
        return " / ".join(f"{d['objects'][o]['sets']['both']['accuracy'][f'level{i}']:.2f}" for i in (1, 2, 3))
    parts = [f"{acc(o)} ({d['objects'][o].get('protocol', 'paper')} protocol)" for o in d["objects"] if o.startswith("A")]
    return "A: " + ", ".join(parts), "0.98 / 1.0 / 0.68"


def _generalisation_short(d: dict) -> tuple[str, str]:
    m = d["magnitude"]
    return (f"direction {100 * d['direction_l2']:.0f} %; RMSE x {m['rmse_x_mm']:.2f}, y {m['rmse_y_mm']:.2f} mm",
            "all; x 1, y 1.91 mm")


def _loop_short(d: dict) -> tuple[str, str]:
    return (", ".join(f"{st['step'].split(':')[0]} {st['status']} by {'+'.join(str(b) for b in st['by'])}"
                      for st in d["steps"]), "−6 mm taught once, then alone; −5 mm from −6 and −4")


def _clearance(d: dict) -> tuple[str, str]:
    return ("; ".join(f"{r['label']}: {r['outcome']}, deepest wall overlap {100 * r['overlap_of_clearance']:.0f} % "
                      f"of the gap" for r in d["rows"]), "C's clearance 0.025 mm (simulated at 0.05 mm)")


def _clearance_short(d: dict) -> tuple[str, str]:
    return ("; ".join(f"{r['label']}: overlap {100 * r['overlap_of_clearance']:.0f} % of the gap" for r in d["rows"]),
            "0.025 mm")


def _campaign_short(d: dict) -> tuple[str, str]:
    return (f"resolved alone over the last {d['n_last']} of {d['n']}: full loop "
            f"{100 * d['resolved_alone_last20']:.0f} %{_best_baseline(d)}", "no campaign (goal ≥ 90 %)")


def _hca_last(d: dict) -> int:
    """The 'last N devices' the report summarises (20 of 50; the last half of a smaller run)."""
    return next(int(k.removeprefix("success_last")) for k in d["summary"]["loop"] if
                k.startswith("success_last") and not k.endswith("wilson95"))


def _hca(d: dict) -> tuple[str, str]:
    n, lp, rt = _hca_last(d), d["summary"]["loop"], d["summary"]["retry"]
    return (f"{d['devices']} devices{' (reduced)' if d['devices'] < 50 else ''}: battery out, undamaged, last {n}: "
            f"full loop {_pct(lp[f'success_last{n}'])} vs retry twice {_pct(rt[f'success_last{n}'])}; operator "
            f"interventions per 10 devices {lp[f'interventions_per10_last{n}']:.1f} vs "
            f"{rt[f'interventions_per10_last{n}']:.1f}; cycle {lp['cycle_time_s']['mean']:.1f} s mean "
            f"(goals ≥ 95 %, ≤ 1 per 10, ≤ 90 s)",
            "the protocol (D3.3 §2); no figures")


def _hca_short(d: dict) -> tuple[str, str]:
    n, lp, rt = _hca_last(d), d["summary"]["loop"], d["summary"]["retry"]
    return (f"last {n} of {d['devices']}: {_pct(lp[f'success_last{n}'])} vs retry {_pct(rt[f'success_last{n}'])}, "
            f"{lp[f'interventions_per10_last{n}']:.1f} interventions per 10", "protocol only (goal ≥ 95 %)")


Headline = Callable[[dict], tuple[str, str]]


@dataclass(frozen=True)
class Row:
    """One known report: its name (reports/NAME.json), where in the seed it comes from, what it
    does, and its headline as (ours, the paper's), long (reports/README.md) and short (README)."""
    name: str
    source: str
    what: str
    long: Headline
    short: Headline


ROWS: list[Row] = [
    Row("bt-vs-fsm", "A.1 §III-A", "BT vs FSM, object A, 100 samples around Table I with a_rz = 0.5 N·m", _bt,
        _bt_short),
    Row("bt-vs-fsm-table1", "A.1 §III-A", "the same, around Table I exactly", _bt, _bt_short),
    Row("bt-vs-fsm-learned-bt", "A.1 §III-A", "the same, around the BT's policy learned from Table I on A", _bt,
        _bt_short),
    Row("bt-vs-fsm-learned-fsm", "A.1 §III-A", "the same, around the FSM's policy learned from Table I on A", _bt,
        _bt_short),
    Row("insertion-objects", "A.1 §III-C", "objects A–D, nominal + 10 randomised trials each (a_rz = 0.5 N·m)",
        _objects, _objects_short),
    Row("wiping", "A.2 §V", "20 s wiping over the curved surface", _wiping, _wiping_short),
    Row("levering", "A.3 §IV", "nominal + 20 randomised trials (offsets, parameters, pushes)", _constrained,
        _constrained_short),
    Row("unscrewing", "A.3 §IV", "nominal + 20 randomised trials (offsets, parameters, pushes)", _constrained,
        _constrained_short),
    Row("learning-insertion", "A.1 §III-B", "PI^BB from Table I on A and C, BT vs FSM, K = 10, board ±0.05 mm", _learning,
        _learning_short),
    Row("transfer", "A.1 §III-C", "A's policy zero-shot on B, C, D and fine-tuned (reduced size)", _transfer,
        _transfer_short),
    Row("task-energy", "D3.3 §3", "CMA-ES learns E_tank(0) of levering and unscrewing", _energy, _energy_short),
    Row("exception-context", "A.4 §4.2", "10-fold CV of the PCT ensemble, levels 1/2/3, per modality", _context,
        _context_short),
    Row("exception-context-ring", "A.4 §4.2", "the copper ring: 10-fold CV, levels 1/2/3, per modality", _ring,
        _ring_short),
    Row("exception-generalisation", "A.4 §4.1", "±5 mm left out of training; novelty of unseen kinds",
        _generalisation, _generalisation_short),
    Row("exception-loop", "A.4 §4.3", "the exception loop through the real server and the simulated operator",
        _loop, _loop_short),
    Row("clearance-c", "A.1 §III-C", "object C at the paper's 0.025 mm clearance: the peg's overlap with the walls",
        _clearance, _clearance_short),
    Row("exception-campaign", "issue 10", "random board offsets in sequence, the knowledge base growing",
        _campaign, _campaign_short),
    Row("exception-campaign-batch", "issue 20", "the same faults, every part held 1.5 mm off in the gripper: "
        "an error only the operator's corrections carry", _campaign, _campaign_short),
    Row("exception-campaign-batch-AD", "issue 20", "the batch's faults on objects A and D, each with its own context "
        "model, one knowledge base", _campaign, _campaign_short),
    Row("disassembly-hca", "D3.3 §2", "the battery out of heat-cost allocators in sequence, full loop vs retry twice",
        _hca, _hca_short),
]

#: the README's generated block lies between these two lines; everything else is hand-written
README_BEGIN = "<!-- results: generated by `reconcell experiment index` from reports/*.json; do not edit -->"
README_END = "<!-- end of results -->"
UNREADABLE = (KeyError, ValueError, TypeError, IndexError, AttributeError, ZeroDivisionError)


def _cell(text: str) -> str:
    """A table cell: one line, no stray column separators."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _headline(fn: Headline, d: dict) -> tuple[str, str]:
    try:
        sim, paper = fn(d)
    except UNREADABLE as e:
        return f"(unreadable: {e!r})", ""
    return _cell(sim), _cell(paper)


def _reports(reports_dir: Path) -> dict[str, dict | None]:
    """reports/*.json by name; a file that does not parse maps to None."""
    out: dict[str, dict | None] = {}
    for p in sorted(reports_dir.glob("*.json")):
        try:
            v = json.loads(p.read_text())
        except ValueError:
            v = None
        out[p.stem] = v if isinstance(v, dict) else None
    return out


def _link(name: str, reports_dir: Path, prefix: str) -> str:
    return f"[{name}]({prefix}{name}.md)" if (reports_dir / f"{name}.md").exists() else name


def _unknown(docs: dict) -> list[tuple[str, dict | None]]:
    known = {r.name for r in ROWS}
    return [(n, d) for n, d in docs.items() if n not in known]


def _what(d: dict | None) -> str:
    """A report without a row: its own title if it has one (``title``, ``what`` or ``experiment``)."""
    if not isinstance(d, dict):
        return "(the JSON does not parse)"
    for k in ("title", "what", "experiment"):
        if isinstance(d.get(k), str):
            return _cell(d[k])
    return "(no index entry yet: see the report)"


def render_index(reports_dir: Path) -> str:
    """The text of reports/README.md from reports_dir/*.json."""
    docs = _reports(reports_dir)
    lines = [HEADER, "| report | paper | what | simulation | paper reports |", "|---|---|---|---|---|"]
    for r in ROWS:
        d = docs.get(r.name)
        if r.name not in docs:
            lines.append(f"| {r.name} | {r.source} | {r.what} | not run yet | |")
            continue
        sim, paper = _headline(r.long, d) if d is not None else ("(the JSON does not parse)", "")
        lines.append(f"| [{r.name}]({r.name}.md) | {r.source} | {r.what} | {sim} | {paper} |")
    for name, d in _unknown(docs):
        lines.append(f"| {_link(name, reports_dir, '')} | – | {_what(d)} | see the report | |")
    return "\n".join(lines) + "\n"


def render_results(reports_dir: Path, prefix: str = "reports/") -> list[str]:
    """The README's one results table (ours beside the seed's), links relative to the README."""
    docs = _reports(reports_dir)
    lines = ["| experiment | seed | reconcell (simulation) | the paper |", "|---|---|---|---|"]
    for r in ROWS:
        if r.name not in docs:
            continue
        d = docs[r.name]
        sim, paper = _headline(r.short, d) if d is not None else ("(the JSON does not parse)", "")
        lines.append(f"| [{r.name}]({prefix}{r.name}.md) | {r.source} | {sim} | {paper} |")
    for name, d in _unknown(docs):
        lines.append(f"| {_link(name, reports_dir, prefix)} | – | {_what(d)} | – |")
    return lines


def replace_block(text: str, begin: str, end: str, body: list[str]) -> str:
    """text with the lines between the marker lines begin and end replaced by body.

    Raises ValueError when a marker is missing (a README edited by hand must keep them)."""
    pat = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
    if not pat.search(text):
        raise ValueError(f"marker lines missing: {begin!r} … {end!r}")
    return pat.sub(lambda _: "\n".join([begin, *body, end]), text, count=1)


def write_index(out_dir: Path, readme: Path | None = None) -> None:
    """Write out_dir/README.md; with readme (the repository's README.md), also its results block."""
    (out_dir / "README.md").write_text(render_index(out_dir))
    if readme is not None and readme.exists() and README_BEGIN in readme.read_text():
        readme.write_text(replace_block(readme.read_text(), README_BEGIN, README_END, render_results(out_dir)))
