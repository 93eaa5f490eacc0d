"""``reconcell``: the command line of the workcell (serve the dashboard, run skills, benchmarks)."""

from __future__ import annotations

import argparse
import ast
import importlib
import os
import sys
from pathlib import Path

import bench
from bench import results as bench_results
from core.exceptions import cli as exceptions_cli
from core.experiments import EXPERIMENTS, README, REPORTS_DIR
from core.experiments import main as exp_main
from core.experiments.index import write_index
from core.learning import cli as learning_cli
from server import export_cli, index_cli, operator

DESCRIPTION = """\
reconcell — a simulated robotic disassembly workcell (Franka Panda, MuJoCo, 1 kHz torque
control) with a web dashboard. Start with `reconcell serve` and open the printed URL."""


def _env(name: str, default):
    return os.environ.get(f"RECONCELL_{name}", default)


def _serve(args) -> int:
    # server.app loads fastapi, viser and the cell: 18 s at import (python -X importtime, 2 cores at
    # load 25), which every other command and `reconcell --help` would pay
    from server.app import serve

    return serve(host=args.host, port=args.port, viser_port=args.viser_port, db_url=args.db,
                 token=args.token) or 0


def bench_names() -> dict[str, str]:
    """bench/bench_NAME.py → {NAME: the first line of its docstring}, read without importing
    them (a benchmark's imports are heavy), so a new module is a new choice with no edit here."""
    out = {}
    for path in sorted(Path(bench.__file__).parent.glob("bench_*.py")):
        try:
            doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        except (OSError, SyntaxError):
            doc = ""
        name = path.stem.removeprefix("bench_")
        first = doc.strip().splitlines()[0] if doc.strip() else ""
        out[name] = first.removeprefix(f"``reconcell bench {name}``:").strip()
    return out


#: experiments that need a live server and the simulated operator (server/loop_experiments.py),
#: beside core/experiments' registry (which never imports the server)
SERVER_EXPERIMENTS = {"exception-loop": "run_loop", "exception-campaign": "run_campaign"}


def experiment_names() -> list[str]:
    return sorted([*EXPERIMENTS, *SERVER_EXPERIMENTS])


def _bench(args) -> int:
    mod = importlib.import_module(f"bench.bench_{args.what}")
    rest = [a for a in args.rest if a != "--save"]
    if len(rest) == len(args.rest):
        return mod.main(rest) or 0
    rc, path = bench_results.run_and_save(args.what, rest, mod.main)
    if rc != 0:
        print(f"not saved: the benchmark exited with {rc}", file=sys.stderr)
        return rc
    print(f"saved {path}", file=sys.stderr)
    return index_cli.main()  # the README's benchmark table follows the saved file


def _run(args) -> int:
    from core.skills.runner import main as run_main  # the simulator: 9 s at import (load 25), `run` only

    return run_main(args) or 0


def _experiment(args) -> int:
    if args.name == "index":
        return index_cli.main(check=args.check)
    if args.name in SERVER_EXPERIMENTS:
        return _server_experiment(args)
    return exp_main(args) or 0


def _server_experiment(args) -> int:
    # a live server's modules (server.testing loads server.app: 18 s at import, python -X importtime,
    # 2 cores at load 25) load only when one of these experiments is asked for
    from server import loop_experiments
    if args.trials is not None and args.trials < 1:
        raise ValueError(f"--trials must be ≥ 1, got {args.trials}")
    out = Path(getattr(args, "out_dir", None) or REPORTS_DIR)
    kw = {"profile": args.profile}
    if args.name == "exception-campaign":
        arms = tuple(a.strip() for a in (args.arms or ",".join(loop_experiments.ARMS)).split(",") if a.strip())
        objects = tuple(o.strip() for o in args.objects.split(",") if o.strip())
        kw.update(arms=arms, hard=not args.simple, batch=args.batch, seed=args.seed, objects=objects)
    getattr(loop_experiments, SERVER_EXPERIMENTS[args.name])(trials=args.trials, workers=args.workers, out_dir=out, **kw)
    write_index(out, readme=README if out == REPORTS_DIR else None)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="reconcell", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    s = sub.add_parser("serve", help="start the cell, the API, the 3D view and the dashboard",
                       description="Start the simulated cell in real-time mode behind the API server and "
                                   "the dashboard. Every option can also be set by an environment "
                                   "variable (shown in brackets).")
    s.add_argument("--host", default=_env("HOST", "127.0.0.1"),
                   help="interface to bind [RECONCELL_HOST] (default 127.0.0.1; any other needs --token)")
    s.add_argument("--port", type=int, default=int(_env("PORT", 8000)),
                   help="HTTP port of the API and dashboard [RECONCELL_PORT] (default 8000)")
    s.add_argument("--viser-port", type=int, default=int(_env("VISER_PORT", 8080)),
                   help="port of the live 3D view [RECONCELL_VISER_PORT] (default 8080)")
    s.add_argument("--db", default=_env("DB", "sqlite:///reconcell.db"),
                   help="SQLAlchemy database URL for runs and recordings [RECONCELL_DB] "
                        "(default sqlite:///reconcell.db)")
    s.add_argument("--token", default=_env("TOKEN", None),
                   help="access token required for mutating requests and WebSockets [RECONCELL_TOKEN]")
    s.set_defaults(func=_serve)

    benches = bench_names()
    b = sub.add_parser("bench", help="run a benchmark and print its figures",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Benchmarks print a table and, as the last line, one JSON object. "
                                   "Options after the name go to the benchmark (try `--help`); "
                                   "`--save` also writes bench/results/NAME.json (the figures with the "
                                   "machine, date and load), which `reconcell experiment index` puts in "
                                   "the README.\n\n"
                                   + "\n".join(f"  {k:<12} {v}" for k, v in benches.items()))
    b.add_argument("what", choices=sorted(benches), help="which benchmark (bench/bench_WHAT.py)")
    b.add_argument("rest", nargs=argparse.REMAINDER, help="options for the benchmark")
    b.set_defaults(func=_bench)

    r = sub.add_parser("run", help="run one skill headless in fast mode and print its result",
                       description="Run one skill in a headless simulation as fast as it goes.")
    r.add_argument("skill", help="skill name (`reconcell run list` lists them)")
    r.add_argument("--preset", default=None, metavar="NAME",
                   help="start from a named parameter set, e.g. table1 for insertion (A.1 Table I); "
                        "default: the skill's defaults (`reconcell run list` lists the presets)")
    r.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a skill parameter over the preset (repeatable)")
    r.add_argument("--json", action="store_true", help="print the result as one JSON object")
    r.add_argument("--plot", metavar="FILE.png", help="save the paper-style figure of the run")
    r.set_defaults(func=_run)

    e = sub.add_parser("experiment", help="reproduce one of the papers' experiments in simulation",
                       description="Writes reports/NAME.md, reports/NAME.json and PNG figures. "
                                   "`reconcell experiment index` regenerates reports/README.md and the "
                                   "README's results tables from reports/*.json and bench/results/*.json.")
    e.add_argument("name", choices=[*experiment_names(), "index"], metavar="NAME",
                   help="one of: " + ", ".join(experiment_names()) + " (core/experiments' registry), "
                        "or index (the tables only, nothing is run)")
    e.add_argument("--check", action="store_true",
                   help="with index: write nothing, exit 1 when a committed table differs from the JSON")
    e.add_argument("--trials", type=int, default=None, help="number of trials (default: the paper's)")
    e.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    e.add_argument("--profile", choices=("expert", "novice"), default="expert",
                   help="exception-loop / exception-campaign: the simulated operator's profile (server/operator.py)")
    e.add_argument("--arms", default=None, metavar="A,B",
                   help="exception-campaign: which of retry,search,context,full,no_probes (default all)")
    e.add_argument("--simple", action="store_true",
                   help="exception-campaign: issue 10's faults (one axis, whole mm) instead of the hard ones")
    e.add_argument("--batch", action="store_true",
                   help="exception-campaign: the hard faults with every part held 1.5 mm off in the gripper "
                        "(server/loop_experiments.py GRASP_BIAS); report exception-campaign-batch")
    e.add_argument("--seed", type=int, default=0,
                   help="exception-campaign: the faults' seed (default 0); another seed's arms join the same "
                        "report as a replicate")
    e.add_argument("--objects", default="A", metavar="A,D",
                   help="exception-campaign: the insertion objects each fault is drawn among (A, or A,D: the "
                        "objects with a shipped context model); more than A writes exception-campaign[-batch]-AD")
    e.set_defaults(func=_experiment)

    exceptions_cli.register(sub)  # `reconcell dataset exceptions`, `reconcell exceptions …`
    learning_cli.add_parser(sub)  # `reconcell learn`
    export_cli.add_parser(sub)  # `reconcell export corrections OUT`
    operator.add_parser(sub)  # `reconcell operator --url URL`
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130
    except ValueError as e:
        print(f"reconcell: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
