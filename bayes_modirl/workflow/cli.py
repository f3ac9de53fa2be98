"""The ``bayes-modirl`` command line.

Every user error ends in one line on stderr (``bayes-modirl: error: ...``) and exit status 2;
no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bayes_modirl.errors import BayesModirlError, InputError
from bayes_modirl.inference.estimators import ESTIMATORS, SPARSE_ESTIMATORS, check_estimator

if TYPE_CHECKING:
    from bayes_modirl.workflow.fit import StudyFit

PROG = "bayes-modirl"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, without the usage block."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise InputError(f"{self.prog}: {message}")


def _number(kind: type, low: float, strict: bool, what: str) -> Callable[[str], Any]:
    """An argparse type: a finite ``kind`` above ``low`` (``strict``) or at least ``low``."""

    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            noun = "a whole number" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {noun}, got {text!r}") from None
        if not (np.isfinite(v) and (v > low if strict else v >= low)):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    return parse


_positive_int = _number(int, 1, False, "at least 1")
_nonnegative_int = _number(int, 0, False, "0 or more")
_positive_float = _number(float, 0.0, True, "a positive number")
_nonnegative_float = _number(float, 0.0, False, "0 or a positive number")


def _add_sampler(
    p: argparse.ArgumentParser,
    *,
    draws: int | None = None,
    warmup: int | None = None,
    chains: int | None = None,
) -> None:
    """``--draws``, ``--warmup`` and ``--chains`` (``None``: the estimator's default)."""
    for flag, default, what in (
        ("--draws", draws, "draws per chain"),
        ("--warmup", warmup, "warm-up per chain"),
        ("--chains", chains, "chains"),
    ):
        shown = "" if default is None else f" ({default})"
        p.add_argument(flag, type=_positive_int, default=default, help=what + shown)


def _add_population(p: argparse.ArgumentParser, what: str) -> None:
    """``--hierarchical``, ``--groups`` and ``--population``."""
    p.add_argument("--hierarchical", action="store_true", help=what)
    p.add_argument("--groups", type=Path, default=None, help="subjects.csv: subject,group")
    p.add_argument(
        "--population",
        choices=["logistic-normal", "dirichlet"],
        default="logistic-normal",
        help="population model of --hierarchical (logistic-normal)",
    )


def _one_cohort_form(args: argparse.Namespace) -> None:
    """``--hierarchical`` and ``--by-subject`` exclude each other."""
    if args.hierarchical and args.by_subject:
        raise InputError("choose one of --hierarchical and --by-subject")


def _spread(text: str) -> float | tuple[float, float]:
    """``M`` (isotropic) or ``ALONG,ACROSS`` (m), each positive."""
    parts = text.split(",")
    if len(parts) > 2:
        raise argparse.ArgumentTypeError(f"expected M or ALONG,ACROSS, got {text!r}")
    values = tuple(_positive_float(p) for p in parts)
    return values[0] if len(values) == 1 else values


def _add_world(p: argparse.ArgumentParser, what: str = "") -> None:
    p.add_argument(
        "--world",
        type=Path,
        default=None,
        help="world file (TOML; `bayes-modirl world` writes the default one)" + what,
    )


def _world(args: argparse.Namespace):
    from bayes_modirl.world.config import WorldConfig
    from bayes_modirl.world.worldfile import read_world

    return WorldConfig() if args.world is None else read_world(args.world)


def _add_cluster(p: argparse.ArgumentParser, unit: str) -> None:
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help=f"run the {unit} on a local Dask cluster of N worker processes "
        "(needs bayes_modirl[cluster]; default: in this process)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help=f"run the {unit} on the Dask cluster of the scheduler at ADDRESS "
        "(tcp://host:8786, or a scheduler file .json)",
    )


def _client(args: argparse.Namespace):
    """A context manager: the Dask client of ``--workers``/``--scheduler``, else ``None``."""
    from bayes_modirl.workflow.cluster import open_client

    return open_client(args.workers, args.scheduler)


def _add_demo_and_world(sub: Any) -> None:
    """The subcommands the demo and the world file."""
    d = sub.add_parser("demo", help="encode and fit the bundled example study, write a report")
    d.add_argument("--out", type=Path, default=Path("report"), help="report folder (report/)")
    d.add_argument("--seed", type=int, default=0, help="random seed (0)")
    _add_sampler(d, draws=500, warmup=300, chains=4)
    d.add_argument(
        "--quick", action="store_true", help="a small run: 2 subjects per group, short chains"
    )

    w = sub.add_parser("world", help="write a world file (the default world, commented)")
    w.add_argument("--out", type=Path, required=True, help="world.toml to write")
    _add_world(w, "; rewrite this one instead, with comments")


def _add_simulate(sub: Any) -> None:
    """The subcommands simulate."""
    s = sub.add_parser("simulate", help="simulate walkers and write the study's CSV files")
    s.add_argument(
        "--weights",
        required=True,
        help="module weights in module order (default world: target,obstacle,walkway, e.g. "
        "0.5,0.3,0.2) or by name (target=0.5,obstacle=0.3,walkway=0.2)",
    )
    s.add_argument(
        "--action-bias",
        default=None,
        help="per-action preference in nats, one per action in turns order, centred to sum "
        "to zero (e.g. 0,0,1.5,0,0 favours going straight); default none",
    )
    s.add_argument(
        "--tracker",
        type=_positive_float,
        default=None,
        metavar="HZ",
        help="write trajectories.csv as a head tracker records the walks at HZ: gait sway "
        "2.5 cm at 0.9 Hz, 3 mm noise, ±20 %% timing jitter, 1 %% lost samples, no heading "
        "(steps.csv stays the exact steps)",
    )
    _add_world(s)
    s.add_argument("--eta", type=_positive_float, default=30.0, help="inverse temperature (30)")
    s.add_argument(
        "--gamma",
        default=None,
        help="the walkers' discount factors in module order (0.6,0.95,0.8) or by name "
        "(walkway=0.8); recorded in the world beside steps.csv; default the world's",
    )
    s.add_argument(
        "--crowd",
        type=Path,
        default=None,
        metavar="DIR",
        help="walk among a recorded crowd (a folder from `import ewap`: its trajectories.csv, "
        "layout.csv and world.toml): each walker replaces one recorded pedestrian, the "
        "others replayed; --subjects is then the number of walkers, --steps (default 20) "
        "the steps each walks",
    )
    s.add_argument("--trials", type=_positive_int, default=4, help="trials per subject (4)")
    s.add_argument(
        "--steps", type=_positive_int, default=None, help="steps per trial (300; 20 with --crowd)"
    )
    s.add_argument("--subjects", type=_positive_int, default=1, help="subjects (1)")
    s.add_argument("--seed", type=int, default=0, help="random seed (0)")
    s.add_argument("--out", type=Path, required=True, help="output folder")


def _add_encode_and_check(sub: Any) -> None:
    """The subcommands encode and check."""
    e = sub.add_parser("encode", help="encode raw trajectories into steps.csv")
    e.add_argument("trajectories", type=Path, help="trajectories.csv (subject, trial, x, y, ...)")
    e.add_argument("layout", type=Path, help="layout.csv (trial, kind, x, y, ...)")
    e.add_argument("--out", type=Path, required=True, help="steps.csv to write")
    _add_world(e, "; recorded beside the steps as steps.world.toml")
    e.add_argument(
        "--chunk-rows",
        type=_nonnegative_int,
        default=None,
        help="rows read at a time, for bounded memory (default: 200000 for files over "
        "64 MiB, else the whole file; 0: the whole file)",
    )
    e.add_argument(
        "--smooth",
        type=_nonnegative_float,
        default=None,
        metavar="SECONDS",
        help="fit every trial's steps to its samples with a least-squares spline, knots "
        "SECONDS apart, and remove the gait sway; 0: resample by arc length (default: fit "
        "trials with times and at least 2 samples per model step, knots one step apart)",
    )

    k = sub.add_parser(
        "check", help="report on a recording before fitting (sampling, turns, actions, plots)"
    )
    k.add_argument("trajectories", type=Path, help="trajectories.csv")
    k.add_argument("layout", type=Path, help="layout.csv")
    k.add_argument("--out", type=Path, required=True, help="folder for the report")
    _add_world(k)


def _add_import(sub: Any) -> None:
    """The subcommand import (crowd recordings into the package's files)."""
    im = sub.add_parser("import", help="convert public crowd recordings into the package's files")
    what = im.add_subparsers(dest="format", required=True, parser_class=_Parser)
    ew = what.add_parser(
        "ewap",
        help="an ETH/UCY 'EWAP' sequence folder (obsmat.txt, map.xml, destinations.txt, "
        "groups.txt)",
        epilog="Writes DIR/trajectories.csv (one subject P<id> per pedestrian), "
        "DIR/layout.csv (walls, each walker's destination, every pedestrian's track and "
        "group), DIR/world.toml (modules goal, wall and pedestrian; one model step per "
        "annotation interval) and DIR/pedestrians.csv (what was kept and why). Then: "
        f"{PROG} encode DIR/trajectories.csv DIR/layout.csv --world DIR/world.toml --out "
        f"DIR/steps.csv; {PROG} fit DIR/steps.csv --hierarchical --json.",
    )
    ew.add_argument("sequence", type=Path, help="the sequence folder")
    ew.add_argument("--out", type=Path, required=True, help="folder to write")
    ew.add_argument(
        "--min-samples",
        type=_positive_int,
        default=5,
        help="pedestrians seen for fewer samples are not subjects (they stay in the others' "
        "scenes) (5)",
    )
    ew.add_argument(
        "--near",
        type=_nonnegative_float,
        default=5.0,
        metavar="METRES",
        help="a destination this near a pedestrian's last sample is its goal; otherwise its "
        "last sample is (5)",
    )
    ew.add_argument(
        "--no-walls",
        dest="walls",
        action="store_false",
        help="leave out the wall module and the walls' rows (walls no one comes near tell "
        "the actions apart on few steps; on ETH the hierarchical fit converges only without "
        "them)",
    )
    ew.add_argument(
        "--speeds",
        type=_nonnegative_float,
        nargs="+",
        metavar="M_PER_S",
        help="walking speeds as part of the action, e.g. --speeds 0 0.7 1.4 (0: stop), each "
        "model step one annotation interval long (default: one speed)",
    )


def _add_fit(sub: Any) -> None:
    """The subcommands fit."""
    f = sub.add_parser("fit", help="fit module weights to steps.csv")
    f.add_argument("steps", type=Path, help="steps.csv (subject, trial, step, action, s_...)")
    f.add_argument(
        "--method",
        choices=list(ESTIMATORS),
        default="nuts",
        help="estimator (nuts); vi: a variational approximation of a --hierarchical fit, "
        "checked by PSIS (warns when Pareto k-hat > 0.7)",
    )
    f.add_argument("--eta", default="free", help="fixed inverse temperature, or 'free' (free)")
    f.add_argument(
        "--gamma",
        default=None,
        help="discount factors: 'free' (inferred on [0.5, 0.99]; nuts, mle), fixed "
        "in module order (0.9,0.8,0.95) or by name (walkway=0.8); default the world's",
    )
    f.add_argument("--alpha", type=_positive_float, default=1.0, help="Dirichlet prior (1)")
    f.add_argument("--delta", type=_positive_float, default=0.05, help="Gridwalk grid step")
    f.add_argument("--seed", type=int, default=0, help="random seed (0)")
    f.add_argument("--by-subject", action="store_true", help="one fit per subject")
    _add_population(f, "joint fit of all subjects with a population")
    f.add_argument(
        "--action-bias",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="add one zero-sum preference per action to the logits (nuts, mle; default: "
        "on when eta is free, off with --eta)",
    )
    _add_sampler(f)
    _add_world(f, "; default: the world recorded beside steps.csv, else the default world")
    f.add_argument(
        "--qtables",
        type=Path,
        default=None,
        help="fit with these unit Q-tables (long CSV module,state,action,q; any task)",
    )
    f.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    f.add_argument("--out", type=Path, default=None, help="folder for NetCDF + summary.csv")
    _add_cluster(f, "subjects of --by-subject")


def _add_fit_sparse(sub: Any) -> None:
    """The subcommands fit-sparse."""
    fs = sub.add_parser(
        "fit-sparse",
        help="fit sparse recordings (fewer samples than model steps) without encoding them",
    )
    fs.add_argument("trajectories", type=Path, help="trajectories.csv with sample times t")
    fs.add_argument("layout", type=Path, help="layout.csv")
    fs.add_argument(
        "--method",
        choices=list(SPARSE_ESTIMATORS),
        default="laplace",
        help="estimator: draws from the Laplace approximation at the maximum-likelihood "
        "estimate (laplace, the default: minutes), the posterior by NUTS (nuts: tens of "
        "minutes per subject), or the estimate alone (mle)",
    )
    fs.add_argument(
        "--position",
        choices=["hidden", "sample"],
        default="hidden",
        help="hidden (default): the walker's body and the head's gait sway are hidden "
        "states, the samples noisy measurements of them; sample: every interval starts at "
        "its recorded sample",
    )
    fs.add_argument(
        "--sigma",
        type=_spread,
        default=None,
        help="hidden: the tracker's noise (m; default inferred); sample: the spread of a "
        "recorded position about the walker's, M or ALONG,ACROSS the path (default 0.035; "
        "with --sway, inferred)",
    )
    fs.add_argument(
        "--sway",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="with --position sample: estimate each trial's gait sway as a sinusoid and "
        "take it off the samples",
    )
    fs.add_argument(
        "--profile-steps",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="choose each walker's model steps per smoothed path length (one ratio for all "
        "its trials) by likelihood (on; off: as many as the smoothed path has step lengths)",
    )
    fs.add_argument(
        "--action-bias",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="add one zero-sum preference per action to the logits (on)",
    )
    fs.add_argument("--alpha", type=_positive_float, default=1.0, help="Dirichlet prior (1)")
    fs.add_argument(
        "--by-subject",
        action="store_true",
        help="one fit per subject (the default without --hierarchical)",
    )
    _add_population(
        fs,
        "a population model over the walkers (each walker's likelihood in its Laplace "
        "form, the population sampled by NUTS; method laplace)",
    )
    _add_sampler(fs)
    fs.epilog = (
        "--draws, --warmup, --chains: NUTS per walker (500, 500, 2; laplace: draws x chains "
        "draws) or, with --hierarchical, the population's sampler (500, 500, 4)"
    )
    fs.add_argument("--seed", type=int, default=0, help="random seed (0)")
    _add_world(fs)
    fs.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    fs.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for NetCDF + summary.csv + fit.json (walkers fitted so far are kept "
        "there and not fitted again)",
    )
    _add_cluster(fs, "walkers")


def _add_reproduce_and_calibrate(sub: Any) -> None:
    """The subcommands reproduce and calibrate."""
    r = sub.add_parser("reproduce", help="reproduce the paper's figures (PNG + CSV)")
    r.add_argument(
        "figure",
        choices=[
            *("fig2", "fig3", "fig4", "fig5", "fig6", "fig7a", "fig7b", "fig7c", "fig7d"),
            *("all", "gridwalk-vs-nuts"),
        ],
        help="a figure of the paper's section 6, all of them, or gridwalk-vs-nuts",
    )
    r.add_argument("--quick", action="store_true", help="small sizes (seconds, not hours)")
    r.add_argument("--seed", type=int, default=0, help="random seed (0)")
    r.add_argument("--out", type=Path, required=True, help="output folder")
    r.add_argument(
        "--force", action="store_true", help="remake figures whose outputs in --out are complete"
    )
    _add_cluster(r, "chunks of the sweeps")

    c = sub.add_parser(
        "calibrate", help="simulation-based calibration of the samplers (ranks, tests, plots)"
    )
    c.add_argument(
        "--quick", action="store_true", help="a small run (minutes) instead of the full size"
    )
    c.add_argument("--out", type=Path, default=Path("calibration"), help="folder (calibration/)")
    c.add_argument(
        "--samplers",
        default=None,
        help="comma-separated: nuts, nuts-eta-free, gridwalk, hierarchical, nuts-gamma-free, "
        "sparse-laplace, sparse-nuts, or all (default: all but the sparse ones)",
    )
    c.add_argument("--sims", type=_positive_int, default=None, help="simulations per sampler")
    c.add_argument("--seed", type=int, default=0, help="random seed (0)")
    _add_cluster(c, "simulations")


def _add_tools(sub: Any) -> None:
    """The subcommands example, cache, qtables and plot."""
    x = sub.add_parser("example", help="rebuild the bundled synthetic example study")
    x.add_argument(
        "--out",
        type=Path,
        default=Path("example"),
        help="folder (example/); the package's own copy is bayes_modirl/data/example "
        "(data/example in the repository)",
    )

    ca = sub.add_parser("cache", help="show or clear the cache (Q-tables, compiled programs)")
    ca_what = ca.add_subparsers(dest="action", required=True, parser_class=_Parser)
    ca_what.add_parser("info", help="the cache folder, what is in it and its size")
    ca_what.add_parser("clear", help="delete everything cached (it is made again on use)")

    q = sub.add_parser("qtables", help="export the unit Q-tables as long CSV")
    q.add_argument("--out", type=Path, required=True, help="CSV file: module,state,action,q")
    q.add_argument(
        "--solver",
        choices=["value-iteration", "q-learning", "sarsa"],
        default="value-iteration",
        help="value iteration on the estimated model (default) or learning from experience",
    )
    _add_world(q)

    pl = sub.add_parser("plot", help="draw unit value functions or trajectories as PNG")
    what = pl.add_subparsers(dest="what", required=True, parser_class=_Parser)
    pv = what.add_parser("values", help="unit value functions per module (paper Fig. 3a)")
    pv.add_argument("--out", type=Path, required=True, help="PNG file")
    _add_world(pv)
    pt = what.add_parser("trajectories", help="trajectories over their layouts (paper Fig. 2)")
    pt.add_argument("folder", type=Path, help="folder with trajectories.csv and layout.csv")
    pt.add_argument("--subject", help="subject to draw (default: the first)")
    pt.add_argument("--trials", help="comma-separated trials (default: up to 6)")
    pt.add_argument("--out", type=Path, required=True, help="PNG file")
    _add_world(pt, "; its object kinds are drawn")
    _add_explain(sub, what)


def _add_explain(sub: Any, plot: Any) -> None:
    """The subcommands explain and plot explain."""
    x = sub.add_parser(
        "explain", help="what drove each step of a fit: probabilities, credits, driver, surprise"
    )
    pe = plot.add_parser("explain", help="one trial of a fit step by step: drivers and credits")
    for p in (x, pe):
        p.add_argument("fit_dir", type=Path, help="a fit's folder (fit --out DIR)")
        p.add_argument("steps", type=Path, help="the steps.csv the fit was made from")
        p.add_argument(
            "--qtables", type=Path, default=None, help="Q-table CSV, for a fit made with one"
        )
    x.add_argument("--out", type=Path, required=True, help="CSV file (steps_explained.csv)")
    pe.add_argument("--subject", required=True, help="the subject to draw")
    pe.add_argument("--trial", required=True, help="the trial to draw")
    pe.add_argument("--out", type=Path, required=True, help="PNG file")
    pe.add_argument(
        "--trajectories",
        type=Path,
        default=None,
        help="trajectories.csv with one sample per model step: the path, coloured by driver",
    )
    pe.add_argument("--layout", type=Path, default=None, help="layout.csv drawn under the path")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (all subcommands)."""
    p = _Parser(prog=PROG, description="Bayesian modular inverse reinforcement learning.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_demo_and_world(sub)
    _add_simulate(sub)
    _add_encode_and_check(sub)
    _add_import(sub)
    _add_fit(sub)
    _add_fit_sparse(sub)
    _add_reproduce_and_calibrate(sub)
    _add_tools(sub)
    return p


def _cmd_simulate(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.simulate import (
        parse_numbers,
        parse_weights,
        simulate_study,
        write_study,
    )

    if args.crowd is not None:
        _simulate_in_crowd(args)
        return
    cfg = _world(args)
    if args.gamma is not None:
        from bayes_modirl.workflow.fit import parse_gamma, world_with_gamma

        gamma = parse_gamma(args.gamma, cfg.module_names)
        if gamma == "free":
            raise InputError("simulate --gamma needs numbers (walkers have fixed discount factors)")
        cfg = world_with_gamma(cfg, gamma)
    w = parse_weights(args.weights, cfg.module_names)
    bias = None if args.action_bias is None else parse_numbers(args.action_bias, "action bias")
    study = simulate_study(
        w,
        args.eta,
        n_subjects=args.subjects,
        n_trials=args.trials,
        n_steps=300 if args.steps is None else args.steps,
        seed=args.seed,
        config=cfg,
        action_bias=bias,
    )
    if args.tracker is not None:
        import dataclasses

        from bayes_modirl.workflow.simulate import tracker_recording
        from bayes_modirl.world.tracker import Tracker

        recorded = tracker_recording(study, Tracker(rate_hz=args.tracker), seed=args.seed)
        study = dataclasses.replace(study, trajectories=recorded)
    for f in write_study(study, args.out):
        print(f)


def _simulate_in_crowd(args: argparse.Namespace) -> None:
    """``simulate --crowd DIR``: walkers with known weights among a recorded crowd."""
    from bayes_modirl.workflow.simulate import (
        CROWD_STEPS,
        parse_numbers,
        parse_weights,
        simulate_in_crowd,
        write_study,
    )
    from bayes_modirl.world.qtables import load_qtables
    from bayes_modirl.world.worldfile import read_world

    if args.world is not None or args.gamma is not None or args.tracker is not None:
        raise InputError("--crowd walks in the crowd's own world.toml: no --world, --gamma "
                         "or --tracker with it")  # fmt: skip
    cfg = read_world(args.crowd / "world.toml")
    study = simulate_in_crowd(
        args.crowd,
        parse_weights(args.weights, cfg.module_names),
        args.eta,
        walkers=args.subjects,
        n_steps=CROWD_STEPS if args.steps is None else args.steps,
        seed=args.seed,
        qtables=load_qtables(cfg),
        action_bias=None
        if args.action_bias is None
        else parse_numbers(args.action_bias, "action bias"),
    )
    for f in write_study(study, args.out):
        print(f)


def _cmd_encode(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.encode import encode_to_csv

    if args.out.is_dir():
        raise InputError(f"--out {args.out}: is a folder; expected the steps.csv to write")
    report = encode_to_csv(
        args.trajectories,
        args.layout,
        args.out,
        _world(args),
        chunk_rows=args.chunk_rows,
        progress=None,
        smooth=args.smooth,
    )
    print(report, file=sys.stderr)
    print(args.out)


def _cmd_fit(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.fit import fit, parse_eta

    eta = parse_eta(args.eta)
    options = {
        k: v
        for k, v in (("draws", args.draws), ("warmup", args.warmup), ("chains", args.chains))
        if v is not None
    }
    check_estimator(
        args.method,
        eta_free=eta is None,
        hierarchical=args.hierarchical,
        sampler_options=bool(options),
    )
    _one_cohort_form(args)
    if args.groups is not None and not args.hierarchical:
        raise InputError("--groups applies to --hierarchical fits")
    if args.qtables is not None and args.world is not None:
        raise InputError("choose one of --qtables and --world")
    if (args.workers or args.scheduler) and not args.by_subject:
        raise InputError("--workers and --scheduler apply to --by-subject fits")
    if ESTIMATORS[args.method].draws:
        from bayes_modirl.inference import enable_compilation_cache

        enable_compilation_cache()
    with _client(args) as client:
        result = fit(
            args.steps,
            method=args.method,
            eta=eta,
            alpha=args.alpha,
            delta=args.delta,
            seed=args.seed,
            by_subject=args.by_subject,
            hierarchical=args.hierarchical,
            groups=args.groups,
            population=args.population,
            qtables=args.qtables,
            world=args.world,
            action_bias=args.action_bias,
            gamma=args.gamma,
            progress=True if args.hierarchical else None,
            client=client,
            checkpoint=args.out if args.by_subject else None,
            **options,
        )
    if _save_or_print_json(result, args):
        return
    print(result.summary().round(4).to_string(index=False))
    _print_contrasts(result)
    if args.out is not None:
        print(f"wrote {args.out}/")


def _print_contrasts(result: StudyFit) -> None:
    """A hierarchical fit with several groups: the differences, as the demo prints them."""
    if result.contrasts:
        from bayes_modirl.workflow.demo import difference_table

        print("\nDifference of population weights between groups:")
        print(difference_table(result.datatree))


def _save_or_print_json(result: StudyFit, args: argparse.Namespace) -> bool:
    """Save a study fit to ``--out`` (its checkpoints then removed) and with ``--json``
    print it; return whether the JSON was printed (then nothing else is)."""
    from bayes_modirl.workflow.fit import clear_checkpoint, write_json_stdout

    if args.out is not None:
        result.save(args.out)
        clear_checkpoint(args.out)
    if args.json:
        write_json_stdout(result.to_json())
    return bool(args.json)


def _cmd_fit_sparse(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.sparse import fit_sparse

    if args.out is not None and args.out.suffix == ".json":
        raise InputError(
            f"--out {args.out}: expected a folder (for fit_<subject>.nc, summary.csv and "
            "fit.json); --json prints the JSON"
        )
    _one_cohort_form(args)
    cfg = _world(args)
    from bayes_modirl.inference import enable_compilation_cache

    # every sparse fit compiles tens of programs (candidate likelihoods, profiles,
    # Hessians); a later run with the same shapes loads them from disk
    enable_compilation_cache()
    with _client(args) as client:
        result = fit_sparse(
            args.trajectories,
            args.layout,
            method=args.method,
            position=args.position,
            world=cfg,
            sigma="infer" if args.sigma is None and args.sway else args.sigma,
            sway=args.sway,
            profile_steps=args.profile_steps,
            action_bias=args.action_bias,
            alpha=args.alpha,
            draws=args.draws,
            warmup=args.warmup,
            chains=args.chains,
            seed=args.seed,
            hierarchical=args.hierarchical,
            progress=True,
            checkpoint=args.out,
            client=client,
            groups=args.groups,
            **({"population": args.population} if args.hierarchical else {}),
        )
    if _save_or_print_json(result, args):
        return
    print(result.summary().drop(columns="warnings").round(4).to_string(index=False))
    _print_contrasts(result)
    for f in result.not_fitted:
        print(f"subject {f['subject']}: not fitted: {f['error']}")
    for f in result.fits:
        for note in f.summary["diagnostics"]["warnings"]:
            print(f"subject {f.subject}: {note}")
    if args.out is not None:
        print(f"wrote {args.out}/")


def _cmd_reproduce(args: argparse.Namespace) -> None:
    from bayes_modirl.inference import enable_compilation_cache
    from bayes_modirl.workflow.experiments import reproduce

    enable_compilation_cache()
    with _client(args) as client:
        runs = reproduce(
            args.figure,
            args.out,
            quick=args.quick,
            seed=args.seed,
            force=args.force,
            client=client,
        )
    for r in runs:
        state = "made" if r.made else "complete, skipped (--force remakes it)"
        print(f"{r.name}: {state}; {r.seconds:.1f} s; {', '.join(r.files)}")


def _cmd_calibrate(args: argparse.Namespace) -> None:
    import dataclasses

    from bayes_modirl.inference import enable_compilation_cache
    from bayes_modirl.workflow.calibrate import (
        DEFAULT_SAMPLERS,
        FULL,
        QUICK,
        SAMPLERS,
        calibrate,
        format_report,
    )

    settings = QUICK if args.quick else FULL
    if args.sims is not None:
        settings = dataclasses.replace(
            settings,
            simulations=args.sims,
            hierarchical_simulations=args.sims,
            sparse_simulations=args.sims,
        )
    names = list(DEFAULT_SAMPLERS)
    if args.samplers is not None:
        names = list(SAMPLERS) if args.samplers == "all" else args.samplers.split(",")
    enable_compilation_cache()
    command = " ".join(
        [f"{PROG} calibrate"]
        + (["--quick"] if args.quick else [])
        + ([f"--samplers {args.samplers}"] if args.samplers is not None else [])
        + ([f"--sims {args.sims}"] if args.sims is not None else [])
        + [f"--seed {args.seed}", f"--out {args.out}"]
    )
    with _client(args) as client:
        report = calibrate(
            args.out,
            settings=settings,
            samplers=[n.strip() for n in names],
            seed=args.seed,
            command=command,
            client=client,
        )
    print(format_report(report))
    print(f"wrote {args.out}/")


def _cmd_example(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.example import write_example

    print(write_example(args.out))


def _cmd_cache(args: argparse.Namespace) -> None:
    from bayes_modirl.cache import CACHE_ENV, cache_dir, cache_info, clear_cache, format_size

    root = cache_dir()
    if args.action == "clear":
        removed = clear_cache()
        files = sum(e.files for e in removed)
        size = format_size(sum(e.bytes for e in removed))
        print(f"removed {files} files ({size}) from {root}")
        return
    entries = cache_info()
    print(f"cache folder: {root} (set {CACHE_ENV} to move it)")
    for e in entries:
        state = f"{e.files} files, {format_size(e.bytes)}" if e.path.exists() else "empty"
        print(f"  {e.name + '/':<9} {state:<22} {e.description}")
    total = format_size(sum(e.bytes for e in entries))
    print(f"total: {sum(e.files for e in entries)} files, {total}")


def _cmd_qtables(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.io import write_qtables_csv
    from bayes_modirl.world.qtables import compute_qtables, load_qtables

    cfg = _world(args)
    if args.solver == "value-iteration":
        tables = load_qtables(cfg)
    else:
        print(f"learning unit Q-tables with {args.solver} ...", file=sys.stderr)
        tables = compute_qtables(cfg, solver=args.solver)
    print(write_qtables_csv(tables, args.out))


def _explained(args: argparse.Namespace) -> Any:
    """The table of ``explain`` for the fit and steps named on the command line."""
    from bayes_modirl.workflow.fit import load_fit
    from bayes_modirl.workflow.io import read_qtables_csv

    qtables = None if args.qtables is None else read_qtables_csv(args.qtables)
    return load_fit(args.fit_dir).explain(args.steps, qtables=qtables)


def _cmd_explain(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.files import atomic_write

    table = _explained(args)
    print(atomic_write(args.out, lambda p: table.to_csv(p, index=False)))


def _plot_explain(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.explain import plot_explain
    from bayes_modirl.workflow.plots import save

    table = _explained(args)
    path = layout = None
    if args.trajectories is not None:
        from bayes_modirl.workflow.io import read_trajectories

        traj = read_trajectories(args.trajectories)
        path = traj[(traj["subject"].astype(str) == args.subject)
                    & (traj["trial"].astype(str) == args.trial)]  # fmt: skip
    if args.layout is not None:
        import pandas as pd

        lay = pd.read_csv(args.layout)
        mine = lay["trial"].astype(str) == args.trial
        if "subject" in lay.columns:
            mine &= lay["subject"].astype(str) == args.subject
        layout = lay[mine]
    save(plot_explain(table, args.subject, args.trial, path=path, layout=layout), args.out)


def _cmd_plot(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow import plots
    from bayes_modirl.world.qtables import load_qtables

    if args.what == "explain":
        _plot_explain(args)
        print(args.out)
        return
    cfg = _world(args)
    if args.what == "values":
        plots.plot_value_functions(load_qtables(cfg), args.out)
    else:
        from bayes_modirl.workflow.io import read_layout, read_trajectories

        traj = read_trajectories(args.folder / "trajectories.csv")
        lay = read_layout(args.folder / "layout.csv", cfg.object_kinds)
        trials = args.trials.split(",") if args.trials else None
        if args.subject is not None and args.subject not in set(traj["subject"]):
            raise InputError(f"{args.folder / 'trajectories.csv'}: no subject {args.subject!r}")
        plots.plot_trajectories(traj, lay, args.out, subject=args.subject, trials=trials)
    print(args.out)


def _cmd_demo(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.demo import run_demo

    if args.quick:
        run_demo(args.out, seed=args.seed, draws=60, warmup=60, chains=2, max_subjects=2)
    else:
        run_demo(args.out, seed=args.seed, draws=args.draws, warmup=args.warmup, chains=args.chains)


def _cmd_check(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.check import check_recording

    report = check_recording(
        args.trajectories, args.layout, args.out, _world(args), world_file=args.world
    )
    print(report)
    print(f"wrote {args.out}/")


def _cmd_world(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.files import atomic_write
    from bayes_modirl.world.worldfile import world_toml

    text = world_toml(_world(args))
    print(atomic_write(args.out, lambda p: p.write_text(text)))


def _cmd_import(args: argparse.Namespace) -> None:
    from bayes_modirl.workflow.ewap import import_ewap

    print(
        import_ewap(
            args.sequence, args.out, min_samples=args.min_samples, near=args.near,
            walls=args.walls, speeds=args.speeds,
        )
    )  # fmt: skip


COMMANDS = {
    "world": _cmd_world,
    "check": _cmd_check,
    "demo": _cmd_demo,
    "simulate": _cmd_simulate,
    "encode": _cmd_encode,
    "import": _cmd_import,
    "fit": _cmd_fit,
    "fit-sparse": _cmd_fit_sparse,
    "example": _cmd_example,
    "reproduce": _cmd_reproduce,
    "qtables": _cmd_qtables,
    "plot": _cmd_plot,
    "explain": _cmd_explain,
    "calibrate": _cmd_calibrate,
    "cache": _cmd_cache,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 user error, 130 interrupted)."""
    try:
        args = build_parser().parse_args(argv)
        COMMANDS[args.command](args)
    except BayesModirlError as e:
        # one line, even where the message quotes a name that holds a line break
        message = str(e).replace("\r", "\\r").replace("\n", "\\n")
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 2
    except OSError as e:  # a path that cannot be read or written
        print(
            f"{PROG}: error: {e.filename}: {e.strerror or e}"
            if e.filename
            else f"{PROG}: error: {e}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 0
