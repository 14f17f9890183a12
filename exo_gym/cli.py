"""The ``exo-gym`` command (also ``python -m exo_gym``).

Bad input prints one line ``exo-gym: error: ...`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        sys.stderr.write(f"exo-gym: error: {message}\n")
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="exo-gym", description="Virtual-control testbed for rehabilitation exoskeletons (MuJoCo + Gymnasium).")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    sub.add_parser("envs", help="list the registered environments and their keyword arguments")

    e = sub.add_parser("evaluate", help="controllers x recovery levels -> table, metrics.csv, actuators.csv")
    e.add_argument("--env", default="exo_gym/Sinusoid-v0", help="environment id (default: %(default)s)")
    e.add_argument(
        "--controller",
        action="append",
        help="controller (repeatable): pid, cmc, none, a trained agent (.zip or run folder; loading it runs"
        " pickle code: only name files you trust), or your own module:Class / file.py:Class. Default: pid, "
        "cmc, the shipped agent, none",
    )
    e.add_argument(
        "--recovery", action="append", type=float, help="recovery level in [0, 1] (repeatable; default: 0 0.15 0.5 0.85)"
    )
    e.add_argument(
        "--episodes",
        type=int,
        default=5,
        help="episodes per cell, seeds --seed.. (default: %(default)s); with more than one, each episode varies as the "
        "env id's `variability` says (envs/*.yaml: start posture, gesture timing) unless --env-kwargs sets "
        "variability itself or --nominal is given, and the table shows 95%% confidence intervals",
    )
    e.add_argument("--nominal", action="store_true", help="run the env exactly as registered (no per-episode variability)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument(
        "--hand",
        default=None,
        help="the hand: mobl (default: the MoBL-ARMS finger from myo-sim) or parametric (the hand-built finger)",
    )
    e.add_argument("--muscles", default=None, help="hand='mobl': all (with the intrinsics RI, LU, UI; default) or extrinsic")
    e.add_argument(
        "--device",
        default=None,
        help="the device worn: serial, linkage, none, or module:Class / file.py:Class (a Device subclass; default: the env's)",
    )
    e.add_argument("--stiffness", default=None, help="exo spring set: high, low, or k1,k2,k3,k4 in N/m")
    e.add_argument("--subject", default=None, help="TH1 or TH2")
    e.add_argument("--finger", default=None, help="index, middle, ring, little (default: index)")
    e.add_argument("--muscle-paths", default=None, help="muscle-path YAML from `exo-gym optimize-moment-arms`")
    e.add_argument(
        "--env-kwargs",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help="env keywords, values in YAML (e.g. init_noise_deg=2 'task_ranges={freq_hz: [0.3, 0.7]}')",
    )
    e.add_argument("--out", default="runs/evaluate", help="output folder (default: %(default)s)")
    e.add_argument(
        "--export-sto",
        action="store_true",
        help="also write each cell's first episode as OpenSim storage files in OUT/sto/ (states, reference .mot, "
        "controls, actuator forces, joint reaction forces)",
    )
    e.add_argument("--no-progress", action="store_true")

    v = sub.add_parser("view", help="run controllers and log the rollouts to Rerun (or open a saved .rrd)")
    v.add_argument("--env", default="exo_gym/Sinusoid-v0", help="environment id (default: %(default)s)")
    v.add_argument("--controller", action="append", help="controller (repeatable; default: pid)")
    v.add_argument("--recovery", action="append", type=float, help="recovery level (repeatable; default: 0.15)")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument(
        "--hand",
        default=None,
        help="the hand: mobl (default: the MoBL-ARMS finger from myo-sim) or parametric (the hand-built finger)",
    )
    v.add_argument("--muscles", default=None, help="hand='mobl': all (with the intrinsics RI, LU, UI; default) or extrinsic")
    v.add_argument(
        "--device",
        default=None,
        help="the device worn: serial, linkage, none, or module:Class / file.py:Class (a Device subclass; default: the env's)",
    )
    v.add_argument("--stiffness", default=None, help="exo spring set: high, low, or k1,k2,k3,k4 in N/m")
    v.add_argument("--subject", default=None)
    v.add_argument("--finger", default=None)
    v.add_argument("--muscle-paths", default=None, help="muscle-path YAML from `exo-gym optimize-moment-arms`")
    v.add_argument(
        "--env-kwargs",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help="env keywords, values in YAML (e.g. init_noise_deg=2 'task_ranges={freq_hz: [0.3, 0.7]}')",
    )
    v.add_argument("--save", default=None, metavar="FILE.rrd", help="write the recording to a file (works headless)")
    v.add_argument("--spawn", action="store_true", help="open the Rerun viewer")
    v.add_argument("--serve", action="store_true", help="serve the web viewer (bound to localhost)")
    v.add_argument("--open", default=None, metavar="FILE.rrd", help="open a saved recording in the viewer")
    v.add_argument(
        "--video",
        default=None,
        metavar="OUT.mp4",
        help="render the rollouts side by side, labelled, to an mp4 (headless: MUJOCO_GL=egl, set if unset)",
    )
    v.add_argument(
        "--fps",
        type=int,
        default=50,
        help="video frame rate: 100, 50, 25, 20 or 10 (default: %(default)s; a frame every 1-10 control steps)",
    )

    t = sub.add_parser("train", help="train an agent with stable-baselines3 (PPO, SAC, TD3)")
    t.add_argument("--algo", default=None, help="ppo, sac or td3 (default: ppo; a resume keeps the run's)")
    t.add_argument("--env", default=None, help="environment id (default: exo_gym/Sinusoid-v0; a resume keeps the run's)")
    t.add_argument(
        "--residual",
        default=None,
        metavar="BASE",
        help="learn a bounded correction on top of a base controller: pid or cmc (scale: the config's "
        "residual_scale, default 0.25); none turns a config's residual off",
    )
    t.add_argument("--recovery", type=float, default=None, help="fixed recovery level in [0, 1]")
    t.add_argument(
        "--recovery-range",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="sample the recovery level per episode (domain randomisation over patients)",
    )
    t.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="environment steps (RL Zoo's meaning: the total for a new run, default from the config; with "
        "--resume, the steps to add; without it a resume finishes the run's budget)",
    )
    t.add_argument("--n-envs", type=int, default=None, help="parallel envs in a DummyVecEnv (default: from the config)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--config", default=None, help="hyper-parameter YAML (default: configs/train/<algo>.yaml)")
    t.add_argument("--out", default=None, help="run folder (default: runs/<algo>/<Env>_<n>)")
    t.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue a run from its newest checkpoint")
    t.add_argument("--eval-freq", type=int, default=None, help="steps between evaluations")
    t.add_argument("--checkpoint-freq", type=int, default=None, help="steps between checkpoints")
    t.add_argument(
        "--muscle-paths", default=None, help="train on a model with these muscle paths (`exo-gym optimize-moment-arms`)"
    )
    t.add_argument(
        "--device", default=None, help="train with another device than the env id's (serial, linkage, none, module:Class)"
    )
    t.add_argument("--hand", default=None, help="train on another hand than the default mobl (parametric)")
    t.add_argument(
        "--env-kwargs",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help="env keywords, values in YAML (e.g. init_noise_deg=2 'task_ranges={freq_hz: [0.3, 0.7]}')",
    )
    t.add_argument("--no-progress", action="store_true")

    t.add_argument(
        "--n-seeds",
        type=int,
        default=1,
        metavar="K",
        help="train K runs with seeds --seed .. --seed+K-1 (folders OUT/seed_<s>) and plot their learning "
        "curves with the 95%% band (OUT/learning_curve.png)",
    )

    x = sub.add_parser("export", help="write a trained agent's actor (normalisation folded in) to ONNX")
    x.add_argument("run", help="run or agent folder, or model .zip")
    x.add_argument("--onnx", required=True, metavar="OUT.onnx", help="where to write the graph")

    o = sub.add_parser("tune", help="hyper-parameter search with Optuna (RL Zoo's convention; resumable SQLite study)")
    o.add_argument("--algo", default="ppo", help="ppo, sac or td3 (default: %(default)s)")
    o.add_argument("--env", default="exo_gym/Sinusoid-v0", help="environment id (default: %(default)s)")
    o.add_argument("--trials", type=int, default=20, help="trials in the study in all (default: %(default)s)")
    o.add_argument("--timesteps", type=int, default=20000, help="training steps per trial (default: %(default)s)")
    o.add_argument(
        "--n-evaluations", type=int, default=4, help="evaluations per trial, the pruner's signal (default: %(default)s)"
    )
    o.add_argument("--eval-episodes", type=int, default=2, help="episodes per evaluation (default: %(default)s)")
    o.add_argument("--backend", default="local", help="local or ray (default: %(default)s)")
    o.add_argument("--jobs", type=int, default=2, help="trials at a time with --backend ray (default: %(default)s)")
    o.add_argument("--seed", type=int, default=0)
    o.add_argument("--out", default=None, help="study folder (default: runs/tune/<algo>_<Env>)")
    o.add_argument("--no-progress", action="store_true")

    w = sub.add_parser("sweep", help="a grid of controllers x recoveries x env kwargs x seeds, in parallel")
    w.add_argument("config", help="sweep YAML, e.g. configs/sweep_design.yaml")
    w.add_argument("--out", default=None, help="output folder (default: runs/sweeps/<config name>)")
    w.add_argument("--backend", default="pool", help="pool (local processes, default) or ray")
    w.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    w.add_argument("--workers", type=int, default=None, help="pool workers (default: one per core)")
    w.add_argument(
        "--env-kwargs",
        nargs="+",
        default=None,
        metavar="KEY=VALUE",
        help="fixed env keywords added to the config's env_kwargs (YAML values, e.g. hypertonia=4 patient=passive)",
    )
    w.add_argument("--no-progress", action="store_true")

    d = sub.add_parser(
        "optimize-design",
        help="design optimisation (seed 000's future work): Optuna on tracking, "
        "device force and JRF; resumable SQLite study, pool or Ray",
    )
    d.add_argument("config", help="study YAML, e.g. configs/design_opt_small.yaml")
    d.add_argument("--out", default=None, help="study folder (default: runs/design_opt/<config name>)")
    d.add_argument("--trials", type=int, default=None, help="finished trials wanted in all (default: the config's)")
    d.add_argument("--backend", default="pool", help="pool (local processes, default) or ray")
    d.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    d.add_argument("--workers", type=int, default=None, help="trials at a time (default: one per core)")
    d.add_argument("--no-progress", action="store_true")

    x = sub.add_parser("experiment", help="run a paper reproduction from a YAML config (see configs/)")
    x.add_argument("config", help="path to the YAML config, e.g. configs/stiffness_study.yaml")
    x.add_argument("--out", default=None, help="output folder (default: runs/<config name>)")
    x.add_argument("--no-progress", action="store_true")

    f = sub.add_parser("fit-moment-arms", help="fit 2nd-order polynomials to moment-arm data (seed 000 Table I, Fig. 4)")
    f.add_argument("data", help="moment-arm CSV (schema: README 'Model fidelity'; default data: exo_gym/data/moment_arms.csv)")
    f.add_argument("--out", default="runs/moment_arms", help="output folder (default: %(default)s)")
    f.add_argument("--subject", default="TH1", help="model finger the data are normalised to: TH1 or TH2")
    f.add_argument("--finger", default="index", help="index, middle, ring, little (default: index)")
    f.add_argument("--degree", type=int, default=2, help="polynomial degree (default: %(default)s, as seed 000)")

    o = sub.add_parser("optimize-moment-arms", help="move muscle sites/wrap cylinders to match fitted moment arms (eq. 2)")
    o.add_argument("--data", default=None, help="moment-arm CSV to fit first (default: the shipped dataset)")
    o.add_argument("--fits", default=None, help="fits.json from `exo-gym fit-moment-arms` (instead of --data)")
    o.add_argument("--out", default="runs/moment_arms", help="output folder (default: %(default)s)")
    o.add_argument("--subject", default="TH1")
    o.add_argument("--finger", default="index")
    o.add_argument(
        "--epsilon-mm",
        type=float,
        default=2.0,
        help="bound on each site/cylinder change, +/- mm at the 93 mm reference finger (default: %(default)s)",
    )
    o.add_argument("--muscle", action="append", help="muscle to optimise (repeatable; default: every muscle with data)")
    o.add_argument("--grid", type=int, default=19, help="joint angles per joint in eq. 2 (default: %(default)s)")
    o.add_argument(
        "--free-unfitted",
        action="store_true",
        help="leave spanned joints without data out of eq. 2 (default: hold them to the initial model)",
    )
    o.add_argument(
        "--init-paths",
        default=None,
        metavar="FILE",
        help="start from this muscle-path file (X0 of eq. 2; bounds are +/- epsilon around it) instead of the "
        "initial model; muscles not optimised keep its paths",
    )
    o.add_argument(
        "--hand",
        default="mobl",
        help="mobl (MyoHand's path sites) or parametric (its sites and wrap cylinders) (default: %(default)s)",
    )
    o.add_argument("--no-progress", action="store_true")

    y = sub.add_parser("synthesize", help="fit seed 001's 1-DOF linkage to a subject's finger (eq. 13-19) -> R, report, plot")
    y.add_argument("--subject", default="TH1", help="TH1 or TH2 (default: %(default)s)")
    y.add_argument("--finger", default="index", help="index, middle, ring, little (default: %(default)s)")
    y.add_argument("--out", default="runs/synthesize", help="output folder (default: %(default)s)")
    y.add_argument("--samples", type=int, default=41, help="samples of the opening gesture (default: %(default)s)")
    y.add_argument("--max-error-mm", type=float, default=10.0, help="eq. 16's bound C on the max error (default: %(default)s)")
    y.add_argument("--maxiter", type=int, default=600, help="trust-constr iterations (default: %(default)s)")
    y.add_argument(
        "--endpoint-weight",
        type=float,
        default=1.0,
        help="weight of the closed- and open-hand samples in eq. 15 (default 1: the seed's objective)",
    )
    y.add_argument(
        "--bounds-scale",
        type=float,
        default=1.0,
        help="scale of the bounds L_b/U_b around the table design (default 1: +/-15 mm on points, "
        "+/-20 mm on guide offsets, +/-0.5 on normals, +/-1 rad on the alpha_2 ends)",
    )
    y.add_argument(
        "--pulley-radius-mm",
        type=float,
        default=None,
        help="the servo's pulley radius [mm] (default 14): a design whose cable travel exceeds 180 deg of it is refused",
    )

    c = sub.add_parser("linkage-check", help="the linkage simulated in MuJoCo against its closed form (eq. 3-12)")
    c.add_argument("--subject", default="TH1", help="TH1 or TH2 (default: %(default)s)")
    c.add_argument("--finger", default="index", help="a finger with a shipped design (default: %(default)s)")
    c.add_argument("--out", default="runs/linkage_check", help="output folder (default: %(default)s)")

    k = sub.add_parser("compare-devices", help="seed 000's serial-spring device vs seed 001's linkage on one finger and gesture")
    k.add_argument("--subject", default="TH1", help="TH1 or TH2 (default: %(default)s)")
    k.add_argument("--finger", default="index", help="a finger with a shipped linkage design (default: %(default)s)")
    k.add_argument("--seed", type=int, default=0)
    k.add_argument("--out", default="runs/compare_devices", help="output folder (default: %(default)s)")

    h = sub.add_parser(
        "hand-check",
        help="a hand's passive moment curves (figure), single-tendon loading vs cadaver data, the healthy patient alone",
    )
    h.add_argument("--hand", default="mobl", help="mobl or parametric (default: %(default)s)")
    h.add_argument("--muscles", default=None, help="hand='mobl': all (default) or extrinsic")
    h.add_argument("--out", default="runs/hand_check", help="output folder (default: %(default)s)")

    b = sub.add_parser("bench", help="environment speed against raw mj_step")
    b.add_argument("--steps", type=int, default=2000)
    b.add_argument("--json", action="store_true", help="print the report as JSON")
    b.add_argument(
        "--myosuite-python",
        default=None,
        metavar="PYTHON",
        help="an interpreter with MyoSuite installed: also time its myoFingerPoseRandom-v0 and report the "
        "ratio of real-time factors (MyoSuite is not a dependency; see the README's Benchmark)",
    )
    return p


def parse_env_kwargs(pairs) -> dict:
    """``KEY=VALUE`` strings -> a dict, each value read as YAML (numbers, lists, dicts, booleans; else a string)."""
    import yaml

    from exo_gym.errors import ParameterError

    out: dict = {}
    for p in pairs or ():
        key, eq, raw = p.partition("=")
        if not eq or not key.isidentifier():
            raise ParameterError(f"--env-kwargs {p!r} must be KEY=VALUE with KEY an env keyword (see `exo-gym envs`)")
        try:
            out[key] = yaml.safe_load(raw) if raw.strip() else raw
        except yaml.YAMLError as e:
            raise ParameterError(f"--env-kwargs {key}={raw!r} is not a YAML value: {str(e).splitlines()[0]}") from None
    return out


def _env_kwargs(args) -> dict:
    kw: dict = dict(parse_env_kwargs(getattr(args, "env_kwargs", None)))
    named = {
        k: getattr(args, k)
        for k in ("device", "hand", "muscles", "stiffness", "subject", "finger", "muscle_paths")
        if getattr(args, k, None) is not None
    }
    both = sorted(set(named) & set(kw))
    if both:
        from exo_gym.errors import ParameterError

        raise ParameterError(f"{both[0]} is given twice (--{both[0].replace('_', '-')} and --env-kwargs); give it once")
    for key in ("device", "hand", "muscles"):
        if getattr(args, key, None) is not None:
            kw[key] = getattr(args, key)
    if args.stiffness is not None:
        s = args.stiffness
        if "," in s:
            try:
                kw["stiffness"] = tuple(float(x) for x in s.split(","))
            except ValueError:
                from exo_gym.errors import ParameterError

                raise ParameterError(f"stiffness={s!r} must be 'high', 'low' or four numbers k1,k2,k3,k4 in N/m") from None
        else:
            kw["stiffness"] = s
    if args.subject is not None:
        kw["subject"] = args.subject
    if args.finger is not None:
        kw["finger"] = args.finger
    if getattr(args, "muscle_paths", None) is not None:
        kw["muscle_paths"] = args.muscle_paths
    return kw


def cmd_envs() -> int:
    from exo_gym.devices import DEVICES
    from exo_gym.registry import DESCRIPTIONS, ENV_SPECS, env_kwargs
    from exo_gym.tasks import TASKS

    print("Registered environments (gymnasium.make(id, **kwargs) after `import exo_gym`; one file each in envs/):")
    for env_id, spec in ENV_SPECS.items():
        print(f"  {env_id:<28} {DESCRIPTIONS[env_id]}  [{', '.join(f'{k}={v!r}' for k, v in spec.items())}]")
    print("\nKeyword arguments of every environment (defaults):")
    notes = {"timestep": "  (the device's largest stable step dividing control_dt: 2 ms for serial and none, 1 ms for linkage)"}
    for k, v in env_kwargs().items():
        print(f"  {k} = {v!r}{notes.get(k, '')}")
    from exo_gym.model.hands import HANDS

    print(f"\ntask: {', '.join(TASKS)}")
    print("hand: " + ", ".join(f"{n} (muscles: {', '.join(c.muscle_sets)})" for n, c in HANDS.items()))
    print("\nDevices (device=...), their control modes and their own keyword arguments (defaults):")
    for name, cls in DEVICES.items():
        opts = ", ".join(f"{k}={v!r}" for k, v in cls.options.items()) or "-"
        print(f"  {name:<8} {cls.description}; control: {', '.join(cls.controls)}; options: {opts}")
    return 0


from exo_gym.fileio import package_dir as _package_dir  # noqa: E402

AGENTS_DIR = _package_dir("exo_gym.agents")  # agents/ in the source tree, the package data in a wheel install


def shipped_agents(env_id: str, env) -> list[str]:
    """The agents in ``agents/`` trained on ``env_id`` that can drive ``env`` as configured now (same spaces,
    same hand: a config without a hand predates the MoBL default, the parametric hand)."""
    import yaml

    from exo_gym.controllers.policy import agent_spaces

    out = []
    for cfg in sorted(AGENTS_DIR.glob("*/config.yaml")):
        agent_cfg = yaml.safe_load(cfg.read_text()) or {}
        if agent_cfg.get("env") != env_id or not any(cfg.parent.glob("*.zip")):
            continue
        trained_hand = (agent_cfg.get("env_kwargs") or {}).get("hand", "parametric")
        obs = env.observation_space.shape
        if agent_cfg.get("residual"):  # it also observes its base's action
            obs = (obs[0] + env.action_space.shape[0],)
        if agent_spaces(cfg.parent) == (obs, env.action_space.shape) and trained_hand == env.sim.built.hand.name:
            out.append(str(cfg.parent))
    return out


def default_controllers(env_id: str, env_kwargs: dict | None = None) -> tuple[str, ...]:
    """pid and cmc where the env's device can take them (asked, not looked up: the linkage's servo takes its
    own pid but no CMC), the shipped agents trained on ``env_id`` and the passive device."""
    from exo_gym.controllers import make_controller
    from exo_gym.errors import ParameterError
    from exo_gym.registry import make_env

    env = make_env(env_id, **(env_kwargs or {})).unwrapped
    out = []
    for name in ("pid", "cmc"):
        try:
            make_controller(name, env).reset(env)
            out.append(name)
        except ParameterError:
            pass
    out += shipped_agents(env_id, env)
    env.close()
    return tuple(out + ["none"])


def cmd_evaluate(args) -> int:
    from exo_gym.controllers.factory import check_controller_spec
    from exo_gym.errors import check_int, check_range
    from exo_gym.experiments.evaluate import evaluate, format_actuators, format_table
    from exo_gym.registry import check_env_id

    check_env_id(args.env)
    check_int("episodes", args.episodes, 1), check_int("seed", args.seed, 0)
    recoveries = tuple(check_range("recovery", r, 0.0, 1.0) for r in (args.recovery or (0.0, 0.15, 0.5, 0.85)))
    for c in args.controller or ():  # usage errors first: nothing is built before they are refused
        check_controller_spec(c)
    controllers = tuple(args.controller or default_controllers(args.env, _env_kwargs(args)))
    from exo_gym.experiments.evaluate import evaluation_kwargs

    kw = evaluation_kwargs(args.env, _env_kwargs(args), args.episodes, args.nominal)
    from exo_gym.experiments.report import evaluate_report, setup_line
    from exo_gym.fileio import output_lock

    with output_lock(args.out):  # CSVs, summary and plots of one run: a second run into it is refused (nothing is created)
        res = evaluate(
            env_id=args.env,
            controllers=controllers,
            recoveries=recoveries,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            env_kwargs=kw,
            progress=not args.no_progress,
        )
        from exo_gym.provenance import provenance_md

        seeds = f"{args.seed}" if args.episodes == 1 else f"{args.seed}..{args.seed + args.episodes - 1}"
        pngs = evaluate_report(
            res,
            args.out,
            setup=setup_line(args.env, kw),
            provenance=provenance_md(
                env=args.env,
                controllers=", ".join(controllers),
                recoveries=", ".join(f"{r:g}" for r in recoveries),
                episodes=f"{args.episodes} per cell",
                seeds=seeds,
                env_kwargs=kw or "none",
            ),
        )
        if args.export_sto:
            import re

            from exo_gym.motion import export_rollout_sto

            sto = Path(args.out) / "sto"
            sto.mkdir(exist_ok=True)
            n = 0
            for (c, r), ro in res.rollouts.items():
                stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{c}_r{r:g}").strip("_")
                n += len(export_rollout_sto(sto, stem, ro))
    print(format_table(res.metrics))
    print(setup_line(args.env, kw))
    bad = sorted({(r["controller"], r["recovery"]) for r in res.metrics if r["unstable"]})
    if bad:
        sys.stderr.write(
            "exo-gym: warning: episodes went unstable (metrics cover the part before the blow-up) in "
            + ", ".join(f"{c} @ recovery {r:g}" for c, r in bad)
            + "\n"
        )
    far = sorted({(r["controller"], r["recovery"]) for r in res.metrics if r.get("outside_envelope")})
    if far:
        sys.stderr.write(
            "exo-gym: warning: a finger left the physiological envelope (faster than 7,800 deg/s or > 10 deg past "
            "its range of motion) in " + ", ".join(f"{c} @ recovery {r:g}" for c, r in far) + "\n"
        )
    print()
    print(format_actuators(res.actuators))
    out = Path(args.out)
    if res.device:  # the device's own metrics (the linkage's: linkage.csv)
        print("\n" + res.device_text)
        print(f"wrote {out / res.device_file}")
    print(f"\nwrote {out / 'metrics.csv'}, {out / 'actuators.csv'}, {out / 'summary.md'} and {', '.join(p.name for p in pngs)}")
    if args.export_sto:
        print(f"wrote {n} OpenSim storage files in {out / 'sto'}")
    return 0


def cmd_view(args) -> int:
    if args.video and "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; MuJoCo reads it on import
    import exo_gym  # noqa: F401
    from exo_gym.controllers import make_controller
    from exo_gym.errors import ParameterError, check_range
    from exo_gym.registry import make_env
    from exo_gym.rollout import rollout
    from exo_gym.viz.rerun_log import Capture, record

    if args.open:
        import shutil
        import subprocess

        if not Path(args.open).is_file():
            raise ParameterError(f"open={args.open!r} does not exist")
        with open(args.open, "rb") as fh:
            magic = fh.read(4)
        if magic != b"RRF2":  # the .rrd container's header
            raise ParameterError(f"open={args.open!r} is not a Rerun recording (.rrd; write one with `exo-gym view --save`)")
        exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        return subprocess.call([exe, "--bind", "127.0.0.1", args.open])  # its server listens on this machine only
    if not (args.save or args.spawn or args.serve or args.video):
        raise ParameterError("view needs an output: --save FILE.rrd, --spawn, --serve or --video OUT.mp4 (or --open FILE.rrd)")
    stride = None
    if args.video:
        if not str(args.video).lower().endswith(".mp4"):
            raise ParameterError(f"video={args.video!r} must be an .mp4 file name")
        if Path(args.video).is_dir() or not os.access(Path(args.video).parent if str(Path(args.video).parent) else ".", os.W_OK):
            raise ParameterError(f"video={args.video!r} cannot be written (a folder, or its folder is missing or not writable)")
    controllers = args.controller or ["pid"]
    recoveries = [check_range("recovery", r, 0.0, 1.0) for r in (args.recovery or [0.15])]
    kw = _env_kwargs(args)
    if "recovery" in kw or "recovery_range" in kw:
        raise ParameterError("--env-kwargs must not set the recovery: view runs each --recovery level (repeat --recovery)")
    probe = make_env(args.env, recovery=recoveries[0], **kw)
    ctrls = [make_controller(c, probe) for c in controllers]
    from exo_gym.controllers.base import check_actions

    for c in ctrls:
        check_actions(c, probe)
    if args.save:  # after validation, before any rollout: a directory or an unmakeable folder is refused
        from exo_gym.fileio import out_dir

        if Path(args.save).is_dir():
            raise ParameterError(
                f"save={args.save!r} is a directory; give a file name, e.g. {str(Path(args.save) / 'view.rrd')!r}"
            )
        try:
            out_dir(Path(args.save).parent or ".")
        except ParameterError as e:
            raise ParameterError(f"save={args.save!r} cannot be written: {str(e).split(': ', 1)[-1]}") from None
        if not os.access(Path(args.save).parent or ".", os.W_OK):
            raise ParameterError(f"save={args.save!r} cannot be written (its folder is not writable)")
    if args.video:
        dt = probe.unwrapped.control_dt
        stride = round(1.0 / (args.fps * dt)) if args.fps > 0 else 0
        if stride < 1 or abs(stride * dt * args.fps - 1.0) > 1e-6:
            raise ParameterError(
                f"fps={args.fps!r} must divide the control rate {1 / dt:g} Hz: valid "
                f"{', '.join(str(round(1 / (k * dt))) for k in (1, 2, 4, 5, 10))}"
            )
    runs, clips = [], []
    for ctrl in ctrls:
        for r in recoveries:
            env = make_env(args.env, recovery=r, **kw)
            cap = Capture.for_sim(env.unwrapped.sim)
            grab = None
            if args.video:
                from exo_gym.viz.video import FrameGrabber

                grab = FrameGrabber(env.unwrapped.sim, stride=stride)

            def on_step(sim, cap=cap, grab=grab):
                cap(sim)
                if grab is not None:
                    grab(sim)

            ro = rollout(env, ctrl, seed=args.seed, on_step=on_step)
            runs.append((f"{ctrl.name}_r{r:g}".replace(".", "p"), ro, cap, env.unwrapped.sim))
            if grab is not None:
                clips.append((f"{ctrl.name}, recovery {r:g}", grab.frames))
                grab.close()
    if args.video:
        from exo_gym.viz.video import write_video

        n, dur = write_video(args.video, clips, fps=args.fps)
        print(f"wrote {args.video} ({len(clips)} rollouts side by side, {n} frames, {dur:.2f} s at {args.fps} fps)")
        if not (args.save or args.spawn or args.serve):
            return 0
    save = args.save
    if args.serve and not save:
        save = "runs/view/latest.rrd"
    record(runs, save=save, spawn=args.spawn)
    if save:
        print(f"wrote {save} ({len(runs)} rollouts: {', '.join(r[0] for r in runs)}); open it with: exo-gym view --open {save}")
    if args.serve:
        # the bundled viewer serves the recording over HTTP + gRPC, bound to the loopback interface only
        # (the SDK's serve_grpc / serve_web_viewer listen on 0.0.0.0)
        import shutil
        import subprocess

        exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        print("serving the web viewer on 127.0.0.1 (Ctrl-C to stop)")
        return subprocess.call([exe, "--serve-web", "--bind", "127.0.0.1", save])
    return 0


def cmd_export(args) -> int:
    from exo_gym.export import export_onnx

    out = export_onnx(args.run, args.onnx)
    print(f"wrote {out}")
    return 0


def cmd_tune(args) -> int:
    from exo_gym.experiments.tune import tune

    folder = tune(
        algo=args.algo,
        env_id=args.env,
        trials=args.trials,
        timesteps=args.timesteps,
        n_evaluations=args.n_evaluations,
        eval_episodes=args.eval_episodes,
        out=args.out,
        backend=args.backend,
        jobs=args.jobs,
        seed=args.seed,
        progress=not args.no_progress,
    )
    best = folder / "best.yaml"
    print(
        f"study: {folder / 'study.db'}"
        + (f"; best hyper-parameters: {best} (train with --config {best})" if best.is_file() else "")
    )
    return 0


def cmd_train(args) -> int:
    from exo_gym.experiments.train import train, train_seeds

    if args.n_seeds != 1:
        if args.resume:
            from exo_gym.errors import ParameterError

            raise ParameterError("--n-seeds cannot be combined with --resume (resume each seed's run folder)")
        folder, png = train_seeds(
            n_seeds=args.n_seeds,
            algo=args.algo,
            env_id=args.env,
            timesteps=args.timesteps,
            n_envs=args.n_envs,
            seed=args.seed,
            recovery=args.recovery,
            recovery_range=tuple(args.recovery_range) if args.recovery_range else None,
            config=args.config,
            out=args.out,
            eval_freq=args.eval_freq,
            checkpoint_freq=args.checkpoint_freq,
            progress=not args.no_progress,
            command="exo-gym " + " ".join(sys.argv[1:]),
            muscle_paths=args.muscle_paths,
            device=args.device,
            hand=args.hand,
            env_kwargs=parse_env_kwargs(args.env_kwargs),
            residual=args.residual,
        )
        print(f"runs: {folder}/seed_*  learning curves: {png}")
        return 0
    run = train(
        algo=args.algo,
        env_id=args.env,
        timesteps=args.timesteps,
        n_envs=args.n_envs,
        seed=args.seed,
        recovery=args.recovery,
        recovery_range=tuple(args.recovery_range) if args.recovery_range else None,
        config=args.config,
        out=args.out,
        resume=args.resume,
        eval_freq=args.eval_freq,
        checkpoint_freq=args.checkpoint_freq,
        progress=not args.no_progress,
        command="exo-gym " + " ".join(sys.argv[1:]),
        muscle_paths=args.muscle_paths,
        device=args.device,
        hand=args.hand,
        env_kwargs=parse_env_kwargs(args.env_kwargs),
        residual=args.residual,
    )
    print(f"run folder: {run}  (evaluate it with: exo-gym evaluate --controller {run})")
    return 0


def cmd_optimize_design(args) -> int:
    from exo_gym.experiments.optimize_design import optimize_design

    folder = optimize_design(
        args.config,
        out=args.out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        trials=args.trials,
        progress=not args.no_progress,
    )
    best = folder / "best_design.yaml"
    print(
        f"study: {folder / 'study.db'}; {folder / 'summary.md'}, {folder / 'trials.csv'}"
        + (f"; best design: {best} (run it with --env-kwargs design={best})" if best.is_file() else "; no feasible design yet")
    )
    return 0


def cmd_sweep(args) -> int:
    import time as _time

    from exo_gym.experiments.report import sweep_report
    from exo_gym.experiments.sweep import load_sweep, run_sweep

    t0 = _time.perf_counter()
    res = run_sweep(
        args.config,
        out=args.out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
        env_kwargs=parse_env_kwargs(args.env_kwargs),
    )
    cfg = load_sweep(args.config)
    from exo_gym.provenance import provenance_md

    pngs = sweep_report(res, res.parent, sorted(cfg["grid"]), provenance=provenance_md(config=args.config))
    print(f"wrote {res} ({_time.perf_counter() - t0:.1f} s), {res.parent / 'summary.md'} and {', '.join(p.name for p in pngs)}")
    return 0


def cmd_experiment(args) -> int:
    from exo_gym.experiments.experiment import run_experiment

    res = run_experiment(args.config, out=args.out, progress=not args.no_progress)
    print(res["summary"])
    out = res["out"]
    print(f"\nwrote {out / 'metrics.csv'}, {out / 'actuators.csv'} and {out / 'summary.md'}")
    return 0


def cmd_synthesize(args) -> int:
    from exo_gym.errors import check_range
    from exo_gym.linkage.synthesis_run import run_synthesis

    c = check_range("max_error_mm", args.max_error_mm, 0.01, 100.0)
    r = None if args.pulley_radius_mm is None else check_range("pulley_radius_mm", args.pulley_radius_mm, 2.0, 50.0) * 1e-3
    _, res, rep = run_synthesis(
        args.subject,
        args.finger,
        out=args.out,
        n=args.samples,
        max_error_m=c * 1e-3,
        maxiter=args.maxiter,
        endpoint_weight=args.endpoint_weight,
        bounds_scale=args.bounds_scale,
        pulley_radius_m=r,
    )
    t, s = rep["table_design"], rep["synthesised"]
    print(f"{args.subject} {args.finger}: {rep['gesture']}, {rep['samples']} samples")
    print(
        f"  table design (Tables 3-4, c2 and alpha_2 range fitted): mean {t['mean_error_mm']:.2f} mm, max {t['max_error_mm']:.2f} mm"
    )
    print(
        f"  synthesised: mean {s['mean_error_mm']:.2f} mm, max {s['max_error_mm']:.2f} mm (C = {s['max_error_constraint_C_mm']:.1f} mm), "
        f"encumbrance margin {s['encumbrance_margin_mm']:.2f} mm, feasible {s['feasible']}"
    )
    if s["at_bounds"]:
        print(f"  on a bound (x {args.bounds_scale:g}): {', '.join(s['at_bounds'])}")
    if not s["feasible"]:
        sys.stderr.write(
            f"exo-gym: synthesis did not meet its constraints (C = {s['max_error_constraint_C_mm']:.1f} mm, "
            f"encumbrance, assembly); see {Path(args.out) / f'synthesis_{args.subject}_{args.finger}.md'}\n"
        )
    tag = f"{args.subject}_{args.finger}"
    out = Path(args.out)
    print(
        f"wrote {out / f'linkage_{tag}.json'}, {out / f'synthesis_{tag}.md'}, {out / f'synthesis_{tag}.json'} and {out / f'synthesis_{tag}.png'}"
    )
    return 0 if s["feasible"] else 1


def cmd_linkage_check(args) -> int:
    from exo_gym.linkage.check import run_check

    res = run_check(args.subject, args.finger, out=args.out)
    for k, v in res.items():
        print(
            f"{args.subject} {args.finger}, {k}: max |MuJoCo - closed form| over {'F' if '(F)' in k else 'A-E'} and the alpha_2 range = {v:.3g} mm"
        )
    tag = f"{args.subject}_{args.finger}"
    print(f"wrote {Path(args.out) / f'linkage_check_{tag}.csv'} and {Path(args.out) / f'linkage_check_{tag}.png'}")
    return 0 if max(res.values()) < 0.1 else 1


def cmd_compare_devices(args) -> int:
    from exo_gym.experiments.compare_devices import compare_devices, format_markdown

    rows = compare_devices(args.subject, args.finger, seed=args.seed, out=args.out)
    print(format_markdown(rows))
    print(f"\nwrote {Path(args.out) / 'compare_devices.csv'} and {Path(args.out) / 'compare_devices.md'}")
    return 0


def cmd_hand_check(args) -> int:
    from exo_gym.experiments.hand_check import format_report, run
    from exo_gym.model.hands import hand_from_options

    hand_from_options(args.hand, "TH1", "index", 0.001, None, args.muscles)  # bad --hand/--muscles: one line, nothing written
    res = run(args.hand, args.muscles, out=args.out)
    print(format_report(res))
    out = Path(args.out)
    print(f"wrote {out / 'passive.csv'}, {out / 'passive.png'}, {out / 'single_muscle.csv'} and {out / 'patient_alone.csv'}")
    return 0


def cmd_bench(args) -> int:
    from exo_gym.errors import ParameterError
    from exo_gym.experiments.bench import format_report, run_bench

    if not 1 <= args.steps <= 10**6:
        raise ParameterError(f"steps={args.steps!r} is out of range; valid range is [1, 1000000]")
    mp = args.myosuite_python
    if mp is not None:
        import shutil

        if shutil.which(mp) is None:  # which() finds only executable files
            raise ParameterError(f"myosuite_python={mp!r} is not an executable interpreter")
    rep = run_bench(steps=args.steps, myosuite_python=mp)
    if args.json:
        import json

        print(json.dumps(rep, indent=2))
    else:
        print(format_report(rep))
    return 0


def cmd_fit_moment_arms(args) -> int:
    from exo_gym.experiments.moment_arms import fit, print_fit_summary

    print_fit_summary(fit(args.data, args.out, args.subject, args.finger, args.degree))
    return 0


def cmd_optimize_moment_arms(args) -> int:
    from exo_gym.errors import ParameterError
    from exo_gym.experiments.moment_arms import optimize, print_optimize_summary

    if not 3 <= args.grid <= 500:
        raise ParameterError(f"--grid={args.grid!r} is out of range; valid range is [3, 500]")
    res = optimize(
        args.out,
        args.data,
        args.fits,
        args.subject,
        args.finger,
        args.epsilon_mm,
        args.muscle,
        args.grid,
        not args.free_unfitted,
        progress=not args.no_progress,
        init_paths=args.init_paths,
        hand=args.hand,
    )
    print_optimize_summary(res)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from exo_gym.errors import ParameterError

    commands = {
        "envs": lambda a: cmd_envs(),
        "evaluate": cmd_evaluate,
        "view": cmd_view,
        "train": cmd_train,
        "sweep": cmd_sweep,
        "experiment": cmd_experiment,
        "bench": cmd_bench,
        "fit-moment-arms": cmd_fit_moment_arms,
        "optimize-moment-arms": cmd_optimize_moment_arms,
        "synthesize": cmd_synthesize,
        "export": cmd_export,
        "tune": cmd_tune,
        "optimize-design": cmd_optimize_design,
        "linkage-check": cmd_linkage_check,
        "compare-devices": cmd_compare_devices,
        "hand-check": cmd_hand_check,
    }
    try:
        return commands[args.cmd](args)
    except ParameterError as e:
        sys.stderr.write(f"exo-gym: error: {e}\n")
        return 2
    except BrokenPipeError:  # e.g. `exo-gym evaluate | head`
        return 0
    except KeyboardInterrupt:
        sys.stderr.write("exo-gym: interrupted (what was finished is already written)\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
