"""``jaxherd`` command line: a thin layer over documented Python functions.

Every subcommand parses its arguments, validates them and calls a function a
notebook user can call too. A usage error (a bad flag, a refused value, spec,
scenario, executor or output directory: :class:`UsageError` and
:class:`jaxherd.validate.ConfigError`) is one line on stderr with exit code 2;
any other exception is a bug and shows its traceback (exit code 1).

On the CPU the command line runs one XLA host device per core (batches are
sharded over devices, so every core works); set ``XLA_FLAGS`` yourself with
``--xla_force_host_platform_device_count=K`` to choose another count.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys

from jaxherd import validate
from jaxherd.constants import DEFAULT_CHUNK_SIZE, PARAMETER, STATIC_DEFAULTS
from jaxherd.validate import ConfigError

DESIGN_FLAGS = (("--alpha-hat", "alpha_hat"), ("--K-p", "K_p"), ("--eps-P", "eps_P"),
                ("--V-A", "V_A"), ("--V-D", "V_D"))


HEATMAP_FLAGS = {"cells": "heatmap", "x": "--x", "y": "--y", "facet": "--facet", "metric": "--metric",
                 "out": "--out", "diff_from": "--diff-from"}
"""The flag of each argument of :func:`jaxherd.plots.heatmap` (``cells`` is the command's DIR)."""
SWEEP_FLAGS = {"out_dir": "--out", "overwrite": "--overwrite", "specialise": "--specialise",
               "chunk_size": "--chunk-size", "lanes": "--lanes"}
"""The flag of each argument of :func:`jaxherd.sweep.run_sweep` its refusals name."""


class UsageError(Exception):
    """A bad argument: reported as one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _parse_set(items) -> dict:
    """``NAME=VALUE`` pairs (VALUE parsed as JSON, so lists work) into a dict."""
    out = {}
    for item in items or ():
        name, sep, raw = item.partition("=")
        if not sep:
            raise UsageError(f"--set: expected NAME=VALUE, got {item!r}")
        try:
            out[name] = json.loads(raw)
        except json.JSONDecodeError:
            raise UsageError(f"--set {name}: {raw!r} is not a number or a list") from None
    return out


def _design_overrides(args) -> dict:
    return {name: getattr(args, name) for _, name in DESIGN_FLAGS if getattr(args, name) is not None}


def _help(name: str) -> str:
    """A parameter's help text, from its row of :data:`jaxherd.constants.PARAMETERS`."""
    p = PARAMETER[name]
    unit = f" [{p.unit}]" if p.unit not in ("1", "count") else ""
    return f"{p.doc}{unit}, in {p.allowed()} (default {p.default:g})"


def _add_design_flags(p):
    p.add_argument("--N", type=int, default=STATIC_DEFAULTS["N"], help=_help("N"))
    for flag, name in DESIGN_FLAGS:
        p.add_argument(flag, dest=name, type=float, default=None, help=_help(name))


def cmd_design(args) -> int:
    from jaxherd.design import design_report
    from jaxherd.types import PARAM_DEFAULTS

    validate.check_N(args.N)
    values = _design_overrides(args)
    validate.check_params(values)
    merged = {k: values.get(k, PARAM_DEFAULTS[k]) for _, k in DESIGN_FLAGS}
    rep = design_report(args.N, **merged)
    if args.json:
        print(json.dumps(rep))
        return 0
    print(f"N = {rep['N']}, alpha_hat = {rep['alpha_hat']:g}, K_p = {rep['K_p']:g}, "
          f"eps_P = {rep['eps_P']:g} m, V_A = {rep['V_A']:g}, V_D = {rep['V_D']:g} m/s "
          f"(alpha_V = {rep['alpha_V']:.4g})")
    print(f"Psi       = {rep['Psi']:.4f} rad   case: {rep['case']}")
    print(f"eps_D     = {rep['eps_D']:.4f} m   formation-target radius")
    print(f"chi       = {rep['chi']:.4f}     eta* = {rep['eta_star']:.4f} rad "
          f"({'used' if rep['eta_star_used'] else 'outside [0, lambda/2]'})")
    print(f"l_xi_min  = {rep['l_xi_min']:.4f} m")
    print(f"eps_B     = {rep['eps_B']:.4f} m   fence circumradius")
    print(f"V_B       = {rep['V_B']:.4f} m/s beacon speed bound (Theorem 3)")
    if not rep["guarantee"]:
        print("warning: alpha_hat <= alpha_V: Theorem 3 guarantees nothing for this design")
    return 0


def _check_episode_flags(args) -> None:
    """The integer and period flags every episode command shares (:mod:`jaxherd.validate`)."""
    validate.check_N(args.N)
    for name in ("seed", "cell", "episode", "horizon"):
        validate.check_int(name, getattr(args, name), f"--{name}")
    validate.check_dt(args.dt, "--dt")


def _scenario(args, overrides: dict):
    """``--scenario`` with ``overrides``, checked (:meth:`jaxherd.scenarios.Scenario.resolve`)."""
    from jaxherd.scenarios import Scenario, ScenarioError

    try:
        return Scenario.resolve(args.scenario, overrides, args.dt)
    except ScenarioError as err:
        raise UsageError(f"--scenario: {err}") from None


def _episode(args, record: bool):
    """Check the episode flags of ``run`` and ``figure`` and simulate: ``(config, result)``."""
    from jaxherd.batch import simulate
    from jaxherd.types import Config

    _check_episode_flags(args)
    scenario = _scenario(args, {**_parse_set(args.set), **_design_overrides(args)})
    config = Config(N=args.N, controller=args.controller, horizon=args.horizon, dt=args.dt,  # checks both
                    **_mismatch_statics(args))
    return config, simulate(scenario, args.seed, args.cell, args.episode, config, record=record,
                            specialise=args.specialise)


def cmd_figure(args) -> int:
    from jaxherd.figures import paper_figures

    if args.frames < 2:
        raise UsageError(f"--frames: must be an integer >= 2, got {args.frames}")
    if args.attack:
        from jaxherd.adversary import load_attack

        try:
            res, config = load_attack(args.attack)
        except (OSError, KeyError, TypeError) as err:
            raise UsageError(f"--attack: {args.attack}: not a saved attack ({err})") from None
    else:
        config, res = _episode(args, record=True)
    paths = paper_figures(res, config, args.out, gif_frames=args.frames)
    print(f"outcome {res.summary['outcome_name']}; wrote {len(paths)} files:")
    print("\n".join(str(p) for p in paths))
    return 0


def cmd_attack(args) -> int:
    from jaxherd.adversary import AttackConfig, NoEscort, attack, save_attack
    from jaxherd.types import Config

    _check_episode_flags(args)
    validate.check_int("seed", args.search_seed, "--search-seed")
    scenario = _scenario(args, {**_parse_set(args.set), **_design_overrides(args)})
    config = Config(N=args.N, controller=args.controller, horizon=args.horizon, dt=args.dt,
                    **_mismatch_statics(args))
    attack_config = AttackConfig(method=args.method, restarts=args.restarts, steps=args.steps,
                                 segments=args.segments, window=args.window, objective=args.objective,
                                 evade=args.evade, no_contact=args.no_contact, law=args.law)
    try:
        report = attack(scenario, attack_config, config, args.seed, args.cell, args.search_seed)
    except NoEscort as err:  # a seed whose episode has no escort: nothing to attack
        raise UsageError(str(err)) from None
    s = report.summary
    path = save_attack(report, args.out, config, scenario.overrides) if args.out else None
    if args.json:
        print(json.dumps(dict(s, theta=report.theta.tolist(), saved=str(path) if path else None)))
        return 0
    print(f"method         {s['method']} ({s['rollouts']} rollouts of {s['window']} periods "
          f"from the formation formed at period {s['escort_start_step']})")
    print(f"worst margin   {s['worst_margin']:.4f} m ({s['objective']})   min_J {s['worst_min_J']:.4f}")
    print(f"outcome        {s['outcome']} (replayed)   breach found: {'yes' if s['breach_found'] else 'no'} "
          f"({s['breach_rollouts']} breaching rollouts)")
    print(f"contacts       {s['contact_rollouts']} of {s['rollouts']} rollouts, "
          f"{s['attacker_closed_rollouts']} of them closed by the attacker")
    if path:
        print(f"saved          {path} (jaxherd figure --attack {path} --out DIR)")
    return 0


def cmd_heatmap(args) -> int:
    from pathlib import Path

    from jaxherd.plots import diff_heatmap, heatmap, metric_name

    metric = metric_name(args.metric) if args.diff_from is None else f"diff_{args.diff_from}"
    out = Path(args.out) if args.out else Path(args.dir) / f"heatmap_{metric}_{args.x}_{args.y}.png"
    if out.suffix not in (".png", ".pdf", ".svg"):
        raise UsageError(f"--out: must end in .png, .pdf or .svg, got {str(out)!r}")
    if args.diff_from is not None:
        if args.metric != "success_rate":
            raise UsageError("--diff-from: draws the success difference; give it without --metric")
        diff_heatmap(args.dir, args.x, args.y, args.diff_from, facet=args.facet, out=out)
    else:
        heatmap(args.dir, args.x, args.y, metric=metric, facet=args.facet, out=out)
    print(out)
    return 0


def cmd_run(args) -> int:
    from jaxherd.types import STRATEGIES

    if args.plot:
        validate.check_output_file(args.plot, "--plot")  # before the episode is simulated
    config, res = _episode(args, record=args.plot is not None)
    s = res.summary
    if args.plot:
        from jaxherd.figures import plot_trajectory

        plot_trajectory(res.frames, res.obstacles, res.params, config, args.plot, s)
    if args.json:
        out = dict(s)
        out["outcome"] = out.pop("outcome_name")
        out["strategy"] = STRATEGIES[out["strategy"]]
        out.update(scenario=args.scenario, seed=args.seed, cell=args.cell, episode=args.episode,
                   controller=args.controller, N=args.N)
        print(json.dumps(out))
        return 0
    print(f"outcome        {s['outcome_name']}")
    print(f"strategy       {STRATEGIES[s['strategy']]} (R_e {s['escape_range']:.2f} m, "
          f"speed {s['speed_fraction']:.2f} V_A)")
    print(f"capture_time   {s['capture_time']:.2f} s")
    print(f"escort_time    {s['escort_time']:.2f} s")
    print(f"event_time     {s['event_time']:.3f} s (when the episode ended, judged in continuous time)")
    print(f"min_J          {s['min_J']:.4f} (alpha_V)   min_J_hat {s['min_J_hat']:.4f} (alpha_hat)")
    print(f"pc_events      {s['pc_events']}")
    print(f"min_clearance  {s['min_clearance']:.3f} m   min_gap {s['min_gap']:.3f} m   "
          f"peak defender speed {s['peak_speed']:.2f} m/s")
    if args.plot:
        print(f"plot           {args.plot}")
    return 0


def cmd_sweep(args) -> int:
    from jaxherd.sweep import run_sweep

    if args.out is None and not args.dry_run:
        raise UsageError("sweep: --out DIR is required (except with --dry-run)")
    validate.check_int("chunk_size", args.chunk_size, "--chunk-size")
    if args.lanes is not None:
        validate.check_int("lanes", args.lanes, "--lanes")
    report = run_sweep(args.spec, args.out, chunk_size=args.chunk_size, overwrite=args.overwrite,
                       dry_run=args.dry_run, progress=not args.quiet, executor=args.executor,
                       address=args.address, lanes=args.lanes, specialise=args.specialise)
    # With progress on, the header was printed before the run.
    print("\n".join(report.lines() if args.dry_run or args.quiet else report.results()))
    return 0


def cmd_rare(args) -> int:
    """``jaxherd rare``: :func:`jaxherd.splitting.run.rare`, or with ``--replay`` a failing particle
    (:func:`jaxherd.splitting.episodes.replay`) summarised and drawn."""
    from jaxherd.types import Config

    if args.replay:
        from jaxherd.splitting.episodes import replay

        if args.plot:
            validate.check_output_file(args.plot, "--plot")  # before the particle is replayed
        res, config = replay(args.replay, args.particle)
        s = res.summary
        print(f"particle {args.particle}: outcome {s['outcome_name']} at {s['event_time']:.3f} s "
              f"(score {s['score']:.4g}; the recording: {s['recorded_outcome']})")
        if args.plot:
            from jaxherd.figures import plot_trajectory

            plot_trajectory(res.frames, res.obstacles, res.params, config, args.plot, s)
            print(f"plot {args.plot}")
        if args.figures:
            from jaxherd.figures import paper_figures

            print("\n".join(str(p) for p in paper_figures(res, config, args.figures)))
        return 0
    if args.scenario is None:
        raise UsageError("rare: give a SCENARIO_OR_SPEC (or --replay FILE)")
    if args.out is None:
        raise UsageError("rare: --out DIR is required")
    from jaxherd.splitting import subset
    from jaxherd.splitting.run import rare, stderr_progress

    validate.check_N(args.N)
    for name in ("seed", "cell", "horizon"):
        validate.check_int(name, getattr(args, name), f"--{name}")
    if args.lanes is not None:
        validate.check_int("lanes", args.lanes, "--lanes")
    validate.check_dt(args.dt, "--dt")
    config = Config(N=args.N, controller=args.controller, horizon=args.horizon, dt=args.dt,
                    **_mismatch_statics(args))
    scenario = _scenario(args, _parse_set(args.set))
    report = rare(scenario, args.event, config=config, particles=args.particles, quantile=args.quantile,
                  repeats=args.repeats, max_levels=args.max_levels, floor=args.floor,
                  stop_below=args.stop_below, mc_episodes=args.mc_episodes, seed=args.seed, cell=args.cell,
                  lanes=args.lanes, score=args.score, method=args.method, accept=args.accept,
                  moves=args.moves, key_moves=args.key_moves, first=args.first,
                  min_lineages=subset.MIN_ROOTS if args.min_lineages is None else args.min_lineages,
                  others=args.others,
                  latent_noise=args.latent_noise, latent_layout=args.latent_layout, out=args.out,
                  progress=None if args.quiet else stderr_progress)
    if args.json:
        print(json.dumps(dict(summary=report.summary, strata=report.strata)))
    else:
        print("\n".join(report.lines()))
    return 0


def _add_rare_parser(sub) -> None:
    p = sub.add_parser("rare", help="a rare failure's probability by splitting episodes (docs/rare.md)")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO_OR_SPEC", help="paper, random or a scenario spec")
    p.add_argument("--event", default="breach", help="breach (default), intrusion, collision or contact")
    p.add_argument("--method", default="ams",
                   help="ams (default: adaptive multilevel splitting) or subset (subset simulation over the "
                   "episodes' latent vector; --particles: samples per level, --quantile: the share p0 that "
                   "seeds the next)")
    p.add_argument("--accept", type=float, default=0.4,
                   help="with --method subset: the acceptance rate its moves adapt toward (default 0.4)")
    p.add_argument("--moves", default="global",
                   help="with --method subset: global (default: pCN on all of z), local (in time: pCN "
                   "on the draws first read at or after a cut period drawn per move), local_own (the cut "
                   "drawn up to the sample's own last draw), local_closest (up to its closest approach) "
                   "or local_near (half of them so, half on the last tenth of the way to it)")
    p.add_argument("--key-moves", type=float, default=0.0,
                   help="with --method subset: the share of moves that propose a fresh episode key, z kept "
                   "(default 0)")
    p.add_argument("--first", type=int, default=0,
                   help="with --method subset: level 0's samples (default 0: as many as a level's; more puts "
                   "every mode of prior mass above about 1/first among the seeds and checks each level "
                   "against them)")
    p.add_argument("--min-lineages", type=int, default=None,
                   help="with --method subset: the fewest of level 0's samples a level's samples may "
                   "descend from before a repeat stops as stuck (default: subset.MIN_ROOTS, 5; docs/rare.md "
                   "uses 10 on episodes, whose levels can hold wells no move travels between)")
    p.add_argument("--others", default="keep",
                   help="with --method subset: how a sample that ends by another failure (not the event, "
                   "success or timeout) scores: keep (default: its running minimum) or inf (outside every "
                   "level)")
    p.add_argument("--latent-noise", default="hash",
                   help="with --method subset: how z draws the sensing noise: hash (default: one coordinate "
                   "per 1 s block, a new value new noise), rotation (the block's noise turned by it) or "
                   "normal (z holds every period's noise)")
    p.add_argument("--latent-layout", action="store_true",
                   help="with --method subset, the paper world: z draws the obstacles' layout, not the key")
    p.add_argument("--score", default="distance",
                   help="breach score: distance (default, the inward distance) or judgment (min J above 0 "
                   "plus the distance)")
    p.add_argument("--particles", type=int, default=100, help="particles per repeat (default 100)")
    p.add_argument("--quantile", type=float, default=0.1,
                   help="share killed per level, in (0, 1) (default 0.1)")
    p.add_argument("--repeats", type=int, default=10, help="independent repeats (default 10)")
    p.add_argument("--max-levels", type=int, default=2000, help="levels per repeat at most (default 2000)")
    p.add_argument("--floor", type=float, default=1e-9,
                   help="smallest probability the levels must be able to reach (default 1e-9)")
    p.add_argument("--stop-below", type=float, default=0.0,
                   help="stop a repeat once its level's probability is below this at 95 %% "
                   "(default 0: never)")
    p.add_argument("--mc-episodes", type=int, default=10_000,
                   help="episodes of each stratum without path randomness (default 10000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cell", type=int, default=0)
    p.add_argument("--controller", default=STATIC_DEFAULTS["controller"],
                   help="a registered controller or an import path module:attr (breach: one that declares "
                   "a containment set)")
    p.add_argument("--horizon", type=int, default=4000, help="control periods (default 4000)")
    p.add_argument("--dt", type=float, default=0.05, help="control period [s] (default 0.05)")
    p.add_argument("--N", type=int, default=3, help="number of defenders")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="any parameter, repeatable")
    p.add_argument("--lanes", type=int, default=None,
                   help="episodes stepped together (default 64 on a CPU; keep it a multiple of 16, or an "
                   "episode's last bits depend on its lane: docs/sweeps.md)")
    p.add_argument("--out", metavar="DIR", help="results and checkpoints (rerun to resume)")
    p.add_argument("--replay", metavar="FILE", help="replay a failing particle of DIR/failures.json instead")
    p.add_argument("--particle", type=int, default=0, help="with --replay: which particle (default 0)")
    p.add_argument("--plot", metavar="FILE", help="with --replay: a trajectory figure")
    p.add_argument("--figures", metavar="DIR", help="with --replay: the Section V figures")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress per level")
    _add_mismatch_flags(p)
    p.set_defaults(func=cmd_rare)


def _add_episode_flags(p):
    p.add_argument("--scenario", default="paper", help="paper, random or a scenario spec file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cell", type=int, default=0, help="a sweep row's key_cell (replays the row)")
    p.add_argument("--episode", type=int, default=0, help="episode index within the cell")
    p.add_argument("--controller", default=STATIC_DEFAULTS["controller"],
                   help="a registered controller (dual_stage, corrected, printed, ...) or an import path "
                        "module:attr (docs/controllers.md)")
    p.add_argument("--horizon", type=int, default=STATIC_DEFAULTS["horizon"], help=_help("horizon"))
    p.add_argument("--dt", type=float, default=STATIC_DEFAULTS["dt"], help=_help("dt"))
    _add_design_flags(p)
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="any traced parameter (docs/model.md#parameters), repeatable")
    _add_mismatch_flags(p)


MISMATCH_FLAGS = {"noise": "--noise", "delay_max": "--delay-max", "inertia": "--inertia",
                  "estimator": "--estimator"}
"""The model-mismatch switches of :class:`jaxherd.types.Config` (docs/model.md#model-mismatch), by flag."""


def _add_mismatch_flags(p):
    p.add_argument("--noise", action="store_true", help=PARAMETER["noise"].doc + " (--set sense_sigma=S)")
    p.add_argument("--delay-max", type=int, default=STATIC_DEFAULTS["delay_max"],
                   help=PARAMETER["delay_max"].doc + " (--set delay=D)")
    p.add_argument("--inertia", choices=PARAMETER["inertia"].choices, default=STATIC_DEFAULTS["inertia"],
                   help=PARAMETER["inertia"].doc + " (--set accel_max=A, lag_tau=T)")
    p.add_argument("--estimator", choices=PARAMETER["estimator"].choices,
                   default=STATIC_DEFAULTS["estimator"], help=PARAMETER["estimator"].doc)
    p.set_defaults(flags=MISMATCH_FLAGS)


def _mismatch_statics(args) -> dict:
    """The :class:`jaxherd.types.Config` mismatch switches of the command line."""
    validate.check_int("delay_max", args.delay_max, "--delay-max")
    return {name: getattr(args, name) for name in MISMATCH_FLAGS}


def _add_specialise_flag(p, default: str):
    p.add_argument("--specialise", action=argparse.BooleanOptionalAction, default=None,
                   help=f"compile the step for the strategies and obstacle kinds drawn only "
                   f"(default: {default})")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxherd", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("design", help="print the formation design (Theorems 2 and 3)")
    _add_design_flags(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("run", help="simulate one episode")
    _add_episode_flags(p)
    _add_specialise_flag(p, "off on a CPU, on elsewhere")
    p.add_argument("--plot", metavar="FILE", help="save a trajectory figure")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("figure", help="the paper's Section V figures of one episode (see docs/figures.md)")
    _add_episode_flags(p)
    _add_specialise_flag(p, "off on a CPU, on elsewhere")
    p.add_argument("--out", metavar="DIR", default="figures", help="output directory (default figures/)")
    p.add_argument("--frames", type=int, default=150, help="frames of the GIF (default 150)")
    p.add_argument("--attack", metavar="FILE", help="replay a saved worst-case attack (attack.json) instead")
    p.set_defaults(func=cmd_figure)

    p = sub.add_parser("attack", help="search the worst-case attacker of a design (escort stage)")
    _add_episode_flags(p)
    p.add_argument("--method", choices=("adam", "cem", "random"), default="adam")
    p.add_argument("--restarts", type=int, default=64, help="restarts / population (default 64)")
    p.add_argument("--steps", type=int, default=200, help="optimiser steps / generations (default 200)")
    p.add_argument("--segments", type=int, default=8, help="heading segments K (default 8)")
    p.add_argument("--window", type=int, default=400, help="escort periods searched (default 400)")
    p.add_argument("--objective", choices=("fence", "J"), default="fence")
    p.add_argument("--evade", action="store_true", help="the attacker evades defenders within R_e")
    p.add_argument("--law", choices=("headings", "farthest", "shadow", "feint"), default="headings",
                   help="attack parametrisation: open-loop headings (default) or a closed-loop law")
    p.add_argument("--no-contact", action="store_true",
                   help="the attacker's velocity passes through the no-contact safety filter")
    p.add_argument("--search-seed", type=int, default=0)
    p.add_argument("--out", metavar="DIR", help="save the worst attack as DIR/attack.json")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_attack)

    p = sub.add_parser("heatmap", help="a metric of a sweep over two fields, with the theory drawn on")
    p.add_argument("dir", help="sweep directory (cells.parquet, manifest.json)")
    p.add_argument("--x", required=True, help="field on the horizontal axis, e.g. alpha_hat")
    p.add_argument("--y", required=True, help="field on the vertical axis, e.g. K_p")
    p.add_argument("--metric", default="success_rate",
                   help="success_rate (default), <outcome>_rate, capture_time, escort_time, or with a "
                        "[sweep] adversary: worst_case_held, breach_found, worst_min_J, worst_margin")
    p.add_argument("--facet", help="one panel per value of this field, e.g. strategy")
    p.add_argument("--diff-from", metavar="NAME",
                   help="draw each controller's success rate minus controller NAME's, on paired episodes "
                        "(the controller axis on --x, --y or --facet)")
    p.add_argument("--out", metavar="FILE", help="output .png, .pdf or .svg (default DIR/heatmap_...png)")
    p.set_defaults(func=cmd_heatmap, flags=HEATMAP_FLAGS)

    p = sub.add_parser("sweep", help="run (or resume) a parameter sweep from a TOML spec")
    p.add_argument("spec", help="sweep spec (TOML), e.g. sweeps/smoke.toml")
    p.add_argument("--out", metavar="DIR",
                   help="output directory or pyarrow URL, e.g. s3://bucket/dir (rerun to resume)")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE,
                   help=f"episodes per compiled batch (default {DEFAULT_CHUNK_SIZE})")
    p.add_argument("--lanes", type=int, default=None,
                   help="episodes stepped together on each device (default: the spec's [sweep] lanes, "
                   "else 64 on a CPU, 8192 on a GPU; keep it a multiple of 16: docs/sweeps.md); a resume "
                   "must use the same")
    _add_specialise_flag(p, "the spec's [sweep] specialise, else off on a CPU, on elsewhere; "
                         "a resume must use the same")
    p.add_argument("--overwrite", action="store_true", help="replace a sweep directory with another spec")
    p.add_argument("--dry-run", action="store_true",
                   help="plan it and time it (local) or count its tasks (ray); write nothing")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local (default): this process; ray: one Ray task per chunk "
                   "(pip install 'jaxherd[ray]')")
    p.add_argument("--address", help="Ray cluster address for --executor ray (default: RAY_ADDRESS or a new "
                   "local cluster)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_sweep, flags=SWEEP_FLAGS)

    _add_rare_parser(sub)
    return parser


def _use_every_core() -> None:
    """One XLA host device per CPU core, unless ``XLA_FLAGS`` already says.

    Effective only before JAX's first computation (when it reads the flags),
    so only the console script (:func:`entry`) calls it: ``main`` called from
    a program that already uses JAX leaves its devices alone.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        count = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={count}".strip()


def main(argv=None) -> int:
    """Run one command; 2 after a one-line usage error on stderr.

    Only :class:`UsageError` and :class:`jaxherd.validate.ConfigError` (which
    every refusal of user input derives from) are usage errors; anything else
    propagates with its traceback, as the bug it is.
    """
    args = None
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UsageError as err:
        print(f"jaxherd: error: {err}", file=sys.stderr)
        return 2
    except ConfigError as err:
        print(f"jaxherd: error: {flag_words(err, getattr(args, 'flags', {}))}", file=sys.stderr)
        return 2


def flag_words(err: ConfigError, flags: dict) -> str:
    """The message of ``err`` in the command line's words: each function argument it names
    (:attr:`jaxherd.validate.ConfigError.arguments`) replaced by its flag in ``flags``.

    An argument is replaced where it stands as a word before the message's first
    colon (``out_dir /tmp/x: ...`` -> ``--out /tmp/x: ...``) and, after it, where it
    is given a value (``lanes=8`` -> ``--lanes 8``, ``overwrite=True`` ->
    ``--overwrite``, ``specialise=False`` -> ``--no-specialise``).
    """
    message = str(err)
    names = [a for a in err.arguments if a in flags]
    if not names:
        return message
    alternatives = "|".join(re.escape(a) for a in names)
    subject, colon, rest = message.partition(":")
    subject = re.sub(rf"(?<![^\s,])({alternatives})(?=[\s,]|$)", lambda m: flags[m[1]], subject)

    def given(m) -> str:
        flag, value = flags[m[1]], m[2]
        if value == "True":
            return flag
        if value == "False":
            return f"--no-{flag[2:]}"
        return f"{flag} {value}"

    rest = re.sub(rf"(?<![^\s(])({alternatives})=([^\s,;)]+)", given, rest)
    return subject + colon + rest


def entry() -> None:
    """The console script: every core in use, the persistent compilation cache
    (``$JAX_COMPILATION_CACHE_DIR``, else :func:`jaxherd.executors.default_cache_dir`), then :func:`main`.

    JAX is not imported here: it reads the cache directory from the environment
    when a command first imports it, and a command that needs no JAX
    (``jaxherd heatmap``) never does.
    """
    from jaxherd import executors

    _use_every_core()
    os.environ.setdefault(executors.CACHE_ENV, executors.default_cache_dir())
    sys.exit(main())


if __name__ == "__main__":
    entry()
