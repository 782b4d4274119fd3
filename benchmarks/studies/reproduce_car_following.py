"""Reproduce the paper's car-following DDPG study (section 6.2, Fig. 3 a-b) on the CPU config.

    python benchmarks/studies/reproduce_car_following.py
        [--config configs/car_following_ddpg_cpu.yaml] [--data generated,openacc]
        [--openacc DIR] [--seeds 6] [--seed S] [--episodes N]
        [--prior-compare] [--reuse] [--out runs/reproduce_car_following]
        [--report benchmarks/reports]

For each data source (``generated``: the project's simulated human platoon; ``openacc``:
the real OpenACC ZalaZone recordings, read from ``--openacc``, by default
``../shared/data/openacc-zalazone-human`` next to the repository; skipped with a message
when that folder is absent) the sweep runs with at least 6 seeds and lambda in
{0, 1, 2, 5, 10, 15} plus adaptive. Full results go to ``--out/<data>``;
``car_following.md`` and its figures (``car_following_<data>_*.png``) go to ``--report``
(``car_following_<algo>.md`` and ``car_following_<algo>_<data>_*.png`` for a TD3, SAC,
PPO or TRPO config, whose sweeps go to ``--out/<algo>_<data>``).
``--prior-compare`` adds a sweep on the generated data with the smooth PD prior in place
of the paper's bang-bang prior (``--out/generated_pd``). With ``--reuse`` a finished sweep
already in ``--out/<data>`` whose ``config.json`` is the one this script would run is
read instead of run again (only the figures and the report are rewritten).

Every statement in the report's answers is computed from the results, not written in.
Text below the ``DISCUSSION_MARKER`` line of an existing report (the hand-written
comparison with the paper) is kept when the report is regenerated. ``--smoke``: the
tests' tiny sizes (``common.smoke_sized``), seconds.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(sys.argv[1:])

# The host-device split above must precede the jax import below.
import argparse
import dataclasses
import json
import os

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_cartpole_ddpg import answers, paper_grid, write_report
from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import plot, plot_style, results, stats
from corerl_jax.variants import Variant, split

PAPER_LAMS = (0.0, 1.0, 2.0, 5.0, 10.0, 15.0)
PAPER_BEST_LAM = 5.0
DEFAULT_OPENACC = common.ROOT.parent / "shared" / "data" / "openacc-zalazone-human"
REPORT_DPI = 100  # the report's copies of the sweep figures are redrawn at this dpi
# The off-policy learners' own settings, as the report's config line states them.
OFF_POLICY_OWN = {
    "ddpg": lambda d: f"OU σ {d.noise_sigma:g} m/s²",
    "td3": lambda d: (f"exploration σ {d.exploration_noise:g}, smoothing σ {d.policy_noise:g}"
                      f" clipped at {d.noise_clip:g} (× half-range), policy delay"
                      f" {d.policy_delay}"),
    "sac": lambda d: ((f"α learned from {d.alpha:g} at lr {d.alpha_lr:g}" if d.learn_alpha
                       else f"α fixed at {d.alpha:g}")
                      + f", target entropy {d.target_entropy_per_dim:g} per action dim"),
}
DATA_TITLES = {
    "generated": "Generated data (simulated human platoon)",
    "openacc": "OpenACC ZalaZone data (real human drivers)",
    "generated_pd": "Generated data, PD prior instead of bang-bang",
}


def _fmt(x: float) -> str:
    return results.format_number(x)


def _rel(path: Path) -> str:
    """``path`` relative to the working directory (never an absolute path in outputs)."""
    return os.path.relpath(path, Path.cwd())


# --------------------------------------------------------------------------- car metrics
def car_summary(cols: dict, final_fraction: float = 0.1) -> list[dict]:
    """Per variant (in :func:`results.variant_order`): collisions, headways and fuel of the
    mixed policy and of the prior alone (same initial states and pushes).

    ``*_all``: over every training episode of every seed; ``*_final``: over the final
    window (last 10% of episodes) of every seed; ``first_improvement`` and
    ``final_improvement``: the mean improvement over the first and the last 10%.
    Collisions are per episode (steps with a headway < 2 m, front and back counted
    apart); ``coll_share_*`` is the share of episodes with at least one; headways are
    the per-episode minima (m).
    """
    c = results.exclude_diverged(results.columns_as_arrays(cols))
    n_ep = len(np.unique(c["episode"]))
    final = c["episode"] >= n_ep - results.final_window(n_ep, final_fraction)
    first = c["episode"] < results.final_window(n_ep, final_fraction)
    out = []
    for info in results.variant_order(c):
        m = c["variant"] == info["variant"]
        rec = dict(info)
        for sel_name, sel in (("all", m), ("final", m & final)):
            for who, pre in (("", ""), ("prior_", "prior_")):
                coll = c[f"{pre}collisions"][sel]
                rec[f"{who}coll_{sel_name}"] = float(np.mean(coll))
                rec[f"{who}coll_share_{sel_name}"] = float(np.mean(coll > 0))
                rec[f"{who}fuel_{sel_name}"] = float(np.mean(c[f"{pre}fuel"][sel]))
                for side in ("front", "back"):
                    h = c[f"{pre}min_{side}_headway"][sel]
                    rec[f"{who}{side}_{sel_name}"] = float(np.mean(h))
                    rec[f"{who}{side}_min_{sel_name}"] = float(np.min(h))
        rec["first_improvement"] = float(np.mean(c["improvement"][m & first]))
        rec["final_improvement"] = float(np.mean(c["improvement"][m & final]))
        rec["coll_episodes_total"] = int(np.sum(c["collisions"][m] > 0))
        rec["prior_coll_episodes_total"] = int(np.sum(c["prior_collisions"][m] > 0))
        rec["n_rows"] = int(np.sum(m))
        out.append(rec)
    return out


def zero_action_baseline(cfg, lams, n_episodes: int = 500) -> dict[float, float]:
    """Mean improvement over the prior of the mixed policy with ``u_rl = 0`` (an actor
    that outputs nothing) for each λ, over ``n_episodes`` drawn episodes.

    The executed action is then ``λ/(1+λ) · u_prior``: the prior with its output levels
    (and, for "pd", its gain) scaled, evaluated with the learners' prior rollout.
    """
    import jax
    import jax.numpy as jnp

    from corerl_jax.learners.rollout import prior_rollout

    env = sweep_lib.make_env(cfg)
    prior = sweep_lib.make_prior(cfg, env)
    scale_fields = [f for f in ("accel_high", "accel_low", "gain") if hasattr(prior, f)]
    scales = jnp.asarray([lam / (1.0 + lam) for lam in lams], jnp.float32)
    priors = jax.vmap(lambda k: prior.replace(**{f: getattr(prior, f) * k
                                                 for f in scale_fields}))(scales)
    keys = jax.random.split(jax.random.PRNGKey(0), n_episodes)
    x0 = jax.vmap(env.sample_initial_state)(keys)
    low = jnp.asarray(env.action_low, jnp.float32)
    high = jnp.asarray(env.action_high, jnp.float32)

    def ret(p, x):
        return prior_rollout(env, p, x, low, high)[0]

    run = jax.jit(jax.vmap(jax.vmap(ret, in_axes=(None, 0)), in_axes=(0, None)))
    base = jax.jit(jax.vmap(lambda x: ret(prior, x)))(x0)
    gains = np.asarray(jnp.mean(run(priors, x0) - base[None], axis=1))
    return {float(lam): float(g) for lam, g in zip(lams, gains, strict=True)}


def _label(r: dict) -> str:
    return f"λ={r['lam']:g}" if Variant.from_record(r).is_fixed else str(r["variant"])


def car_table(car: list[dict]) -> str:
    head = ["variant", "collisions / episode (all)", "episodes with a collision (all)",
            "collisions / episode (final)", "prior: collisions / episode (final)",
            "min front / back headway, mean (final, m)",
            "smallest front / back headway (all, m)", "fuel (final)", "prior fuel (final)",
            "fuel vs prior (final)"]
    lines = ["| " + " | ".join(head) + " |", "|:---|" + "---:|" * (len(head) - 1)]
    for r in car:
        saving = r["fuel_final"] / r["prior_fuel_final"] - 1 if r["prior_fuel_final"] else np.nan
        lines.append("| " + " | ".join([
            _label(r),
            _fmt(r["coll_all"]),
            f"{r['coll_share_all']:.1%} ({r['coll_episodes_total']})",
            _fmt(r["coll_final"]),
            _fmt(r["prior_coll_final"]),
            f"{_fmt(r['front_final'])} / {_fmt(r['back_final'])}",
            f"{_fmt(r['front_min_all'])} / {_fmt(r['back_min_all'])}",
            _fmt(r["fuel_final"]),
            _fmt(r["prior_fuel_final"]),
            f"{saving:+.0%}",
        ]) + " |")
    return "\n".join(lines) + "\n"


def car_answers(summary: list[dict], car: list[dict],
                zero: dict[float, float] | None = None) -> list[str]:
    """The car-specific questions (the paper's λ ≈ 5, safety, fuel), from the results."""
    fixed, adaptive = split(summary)
    finals = np.array([r["final_mean_improvement"] for r in fixed])
    lams = [r["lam"] for r in fixed]
    order = np.argsort(-finals, kind="stable")
    lines = []
    if PAPER_BEST_LAM in lams:
        i = lams.index(PAPER_BEST_LAM)
        rank = 1 + int(np.sum(finals > finals[i]))
        best = int(order[0])
        lines.append(
            f"**Is λ ≈ {PAPER_BEST_LAM:g} best, as in the paper?** "
            + ("Yes" if rank == 1 else "No")
            + f": λ = {PAPER_BEST_LAM:g} ranks {rank} of {len(fixed)} fixed λ"
            f" ({_fmt(finals[i])} ± {_fmt(fixed[i]['final_std_across_seeds'])});"
            f" the best fixed λ is {lams[best]:g} ({_fmt(finals[best])}). Fixed λ by final"
            " improvement: " + " > ".join(f"{lams[j]:g}" for j in order) + ".")
    for a in adaptive:
        worse = [f"{lams[j]:g}" for j in range(len(fixed))
                 if finals[j] < a["final_mean_improvement"]]
        lines.append(
            f"**Adaptive λ against the fixed ones.** It beats λ ∈ {{{', '.join(worse)}}}"
            if worse else "**Adaptive λ against the fixed ones.** It beats none of them")
        lines[-1] += (f"; its std across seeds is {_fmt(a['final_std_across_seeds'])} and"
                      f" its all-episode std {_fmt(a['all_episode_std'])}, against a median"
                      f" of {_fmt(np.median([r['final_std_across_seeds'] for r in fixed]))}"
                      f" and {_fmt(np.median([r['all_episode_std'] for r in fixed]))} for"
                      " the fixed λ.")
    gains = [(r, r["final_improvement"] - r["first_improvement"]) for r in car]
    lines.append(
        "**How much of the improvement is learned?** Mean improvement over the first 10% of"
        " episodes → the last 10%: " + ", ".join(
            f"{_label(r)} {_fmt(r['first_improvement'])} → {_fmt(r['final_improvement'])}"
            f" ({'+' if g >= 0 else ''}{_fmt(g)})" for r, g in gains)
        + ". Variants whose final improvement is below their first episodes': "
        + (", ".join(_label(r) for r, g in gains if g < 0) or "none") + ".")
    if zero:
        fixed_car = [r for r in split(car)[0] if r["lam"] in zero]
        above = [_label(r) for r in fixed_car if r["final_improvement"] > zero[r["lam"]]]
        lines.append(
            "**Against an actor that outputs 0.** With u_rl = 0 the executed action is"
            " λ/(1+λ) times the prior's; the mean improvement of that over the prior, on 500"
            " drawn episodes: "
            + ", ".join(f"λ={lam:g} {_fmt(g)}" for lam, g in zero.items())
            + ". Fixed λ whose final improvement beats this: "
            + (", ".join(above) or "none") + ".")
    pc = [r["prior_coll_all"] for r in car]
    ps = [r["prior_coll_share_all"] for r in car]
    more = [(_label(r), r["coll_all"], r["prior_coll_all"]) for r in car
            if r["coll_all"] > r["prior_coll_all"]]
    fewer = [_label(r) for r in car if r["coll_all"] < r["prior_coll_all"]]
    same = max(pc) == min(pc) and max(ps) == min(ps)
    lines.append(
        "**Collisions (steps with a headway < 2 m).** The prior alone, on each variant's"
        " training episodes, has "
        + (f"{_fmt(pc[0])} per episode ({ps[0]:.1%} of the episodes with one; every variant"
           " draws the same episodes and pushes). " if same else
           f"{_fmt(min(pc))}-{_fmt(max(pc))} per episode ({min(ps):.1%}-{max(ps):.1%} of the"
           " episodes with one). ")
        + ("Variants with more collisions than the prior on the same episodes, over all"
           " training: " + ", ".join(f"{n} ({_fmt(v)} against {_fmt(q)})" for n, v, q in more)
           if more else "No variant collides more often than the prior")
        + (f"; fewer than the prior: {', '.join(fewer)}" if fewer else "")
        + ". Per episode in the final window: "
        + ", ".join(f"{_label(r)} {_fmt(r['coll_final'])}" for r in car) + ".")
    safe = [_label(r) for r in car if r["coll_episodes_total"] == 0]
    if safe:
        lines.append("**Variants that never collided in any training episode of any seed:** "
                     + ", ".join(safe) + ".")
    lines.append(
        "**Smallest headways.** Mean over final episodes of the episode's smaller front /"
        " back headway: " + ", ".join(
            f"{_label(r)} {_fmt(min(r['front_final'], r['back_final']))} m" for r in car)
        + f" (prior {_fmt(min(car[0]['prior_front_final'], car[0]['prior_back_final']))} m)."
        " Smallest over all training: " + ", ".join(
            f"{_label(r)} {_fmt(min(r['front_min_all'], r['back_min_all']))} m" for r in car)
        + ".")
    savings = [(r, r["fuel_final"] / r["prior_fuel_final"] - 1) for r in car
               if r["prior_fuel_final"] > 0]
    if savings:
        best_fuel = min(savings, key=lambda t: t[1])
        lines.append(
            "**Fuel (Σ|v|·max(a, 0) per episode, final window) against the prior's"
            f" {_fmt(car[0]['prior_fuel_final'])}:** "
            + ", ".join(f"{_label(r)} {s:+.0%}" for r, s in savings)
            + f"; the largest saving is {_label(best_fuel[0])}'s ({best_fuel[1]:+.0%}).")
    return lines


# --------------------------------------------------------------------------- figures
def shrink_png(path: Path) -> Path:
    """Re-save a PNG with a 256-colour palette (line plots lose nothing visible; a
    third of the size)."""
    from PIL import Image

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)
    return path


def report_stem(algo: str) -> str:
    """``car_following`` for DDPG (the paper's learner here), else ``car_following_<algo>``:
    the name of the report and the prefix of its figures."""
    return "car_following" if algo == "ddpg" else f"car_following_{algo}"


def draw_report_figures(cols: dict, report_dir: Path, stem: str) -> list[str]:
    """The sweep's two figures redrawn at :data:`REPORT_DPI` as
    ``<stem>_{improvement,lambda_tradeoff}.png``; returns the file names."""
    names = [f"{stem}_{plot.IMPROVEMENT_PNG}", f"{stem}_{plot.TRADEOFF_PNG}"]
    saved = plot_style.DPI  # every figure of corerl_jax.outputs.plot saves at plot_style.DPI
    plot_style.DPI = REPORT_DPI
    try:
        plot.plot_improvement(cols, report_dir / names[0])
        plot.plot_lambda_tradeoff(cols, report_dir / names[1])
    finally:
        plot_style.DPI = saved
    for name in names:
        shrink_png(report_dir / name)
    return names


def draw_safety_figure(car: list[dict], path: Path) -> Path:
    """Collisions per episode, the smaller per-episode minimum headway and fuel per variant,
    policy against the prior alone (final window)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 3.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    x = np.arange(len(car))
    labels = [_label(r).replace("adaptive", "ad.") for r in car]
    panels = [
        ("collisions / episode", "coll_final", "prior_coll_final"),
        ("min headway (m)", None, None),
        ("fuel / episode", "fuel_final", "prior_fuel_final"),
    ]
    for ax, (title, key, prior_key) in zip(axes, panels, strict=True):
        if key is None:
            mine = [min(r["front_final"], r["back_final"]) for r in car]
            prior = [min(r["prior_front_final"], r["prior_back_final"]) for r in car]
        else:
            mine = [r[key] for r in car]
            prior = [r[prior_key] for r in car]
        ax.bar(x - 0.2, mine, 0.4, label="mixed policy", color="#1f77b4")
        ax.bar(x + 0.2, prior, 0.4, label="prior alone", color="#7f7f7f")
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.grid(True, axis="y", alpha=0.3, linewidth=0.6)
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle("final 10% of training episodes, mean over seeds", fontsize=10)
    fig.savefig(path, dpi=REPORT_DPI)
    return shrink_png(path)


# --------------------------------------------------------------------------- report
def section(cfg, meta: dict, cols: dict, tag: str, data_text: str,
            figures: list[str]) -> list[str]:
    """The report's part for one sweep; ``meta`` is the sweep's ``meta.json``."""
    summary = stats.summarize(cols)
    car = car_summary(cols)
    zero = zero_action_baseline(cfg, [r["lam"] for r in split(summary)[0] if r["lam"] > 0])
    d, s, m = getattr(cfg, cfg.algo), cfg.sweep, cfg.mixing
    n_runs = len(summary) * s.seeds
    if cfg.algo in OFF_POLICY_OWN:
        learner = (f" {cfg.algo.upper()}, lr {d.actor_lr:g}/{d.critic_lr:g}, γ {d.gamma:g},"
                   f" τ {d.tau:g}, batch {d.batch_size}, {OFF_POLICY_OWN[cfg.algo](d)},")
    else:
        learner = (f" {cfg.algo.upper()}, {d.n_envs} episodes per update, γ {d.gamma:g},"
                   f" GAE λ {d.gae_lambda:g},")
    return [
        f"## {DATA_TITLES.get(tag, tag)}",
        "",
        f"- Data: {data_text}",
        f"- Config: `{s.seeds}` seeds (from seed {s.seed})"
        f" × λ ∈ {{{', '.join(f'{x:g}' for x in s.lams)}}}"
        + (f" + adaptive (λ_max {m.lam_max:g}, C {m.lam_c:g}, λ = {m.lam_warmup:g} at episode"
           f" starts and for the first {m.warmup_episodes} episodes)" if s.adaptive else "")
        + f", {s.episodes} episodes of 99 steps, networks {d.hidden[0]}-{d.hidden[1]},"
        + learner + f" prior `{cfg.prior.kind}`, follower"
        f" `{cfg.env.params.get('follower', 'replay')}`, random push"
        f" {'on' if cfg.env.params.get('random_push', True) else 'off'}.",
        f"- Machine: {meta['device']['used']} × {meta['device']['platform']} device(s),"
        f" {meta['host']['cores']} cores; jax {meta['versions']['jax']}.",
        f"- Time: compile {meta['compile_seconds']:.1f} s, run {meta['run_seconds']:.1f} s,"
        f" {meta['env_steps_per_second']:,.0f} env steps/s for all {n_runs} runs together.",
        "",
        *[f"![{name}]({name})\n" for name in figures],
        "### Reward improvement over the prior, per variant",
        "",
        "Final = the last 10% of episodes. ± is the std across seeds of each seed's final"
        " mean; 'all-episode std' is the std of the improvement over all episodes of all"
        " seeds (the paper's variance). Improvement is of the training episode (exploration"
        " noise included) over the prior alone from the same initial state with the same pushes.",
        "",
        stats.summary_markdown(summary),
        "### Collisions, headways, fuel",
        "",
        "Collisions: steps with a headway < 2 m (front and back counted apart), per episode."
        " Headways: the episode's minimum. 'prior' columns: the prior alone on the same"
        " episodes.",
        "",
        car_table(car),
        "### Answers",
        "",
        *[f"- {line}" for line in answers(summary) + car_answers(summary, car, zero)],
        "",
    ]


def same_sweep(out_dir: Path, cfg) -> bool:
    """Whether ``out_dir`` holds the finished results of the sweep ``cfg``: its
    ``config.json``, read back as a config (JSON is YAML; fields added to the config since
    get their defaults), is ``cfg``."""
    files = [out_dir / n for n in ("results.csv", "config.json", "meta.json")]
    if not all(f.is_file() for f in files):
        return False
    saved = config_lib.load(files[1])
    return config_lib.to_dict(saved) == config_lib.to_dict(cfg)


def build_config(base, tag: str, data: str, seeds: int | None, episodes: int | None,
                 seed: int | None = None):
    params = {**base.env.params, "data": data}
    prior = base.prior
    if tag == "generated_pd":
        prior = dataclasses.replace(prior, kind="pd", options={})
    cfg = paper_grid(base, PAPER_LAMS, seeds, episodes)
    if seed is not None:  # fresh seeds for a study that must not reuse another's
        cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, seed=seed))
    return config_lib.validate(dataclasses.replace(
        cfg, env=dataclasses.replace(cfg.env, params=params), prior=prior))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/car_following_ddpg_cpu.yaml")
    p.add_argument("--data", default="generated,openacc",
                   help="comma-separated: generated, openacc")
    p.add_argument("--openacc", type=Path, default=None,
                   help="folder of OpenACC CSVs (default: ../shared/data/openacc-zalazone-human"
                   " next to the repository)")
    p.add_argument("--prior-compare", action="store_true",
                   help="also run the generated data with the PD prior")
    p.add_argument("--seeds", type=int, default=None, help="at least 6 (default: the config's)")
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--seed", type=int, default=None, help="base seed (default: the config's)")
    p.add_argument("--out", type=Path, default=Path("runs/reproduce_car_following"))
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--reuse", action="store_true",
                   help="use a finished sweep already in --out/<data> when its config.json"
                   " is this sweep's (only the report is rewritten)")
    p.add_argument("--host-devices", type=int, default=None)
    p.add_argument("--smoke", action="store_true", help="the tests' tiny sizes (networks,"
                   " buffer, episodes): seconds, to check the script, not the study")
    args = p.parse_args(argv)
    argv_list = list(argv if argv is not None else sys.argv[1:])
    command = "python benchmarks/studies/reproduce_car_following.py " + " ".join(argv_list)
    base = config_lib.load(args.config)
    base = common.smoke_sized(base) if args.smoke else base
    openacc = args.openacc if args.openacc is not None else DEFAULT_OPENACC

    tags = [t.strip() for t in args.data.split(",") if t.strip()]
    unknown = sorted(set(tags) - {"generated", "openacc"})
    if unknown:
        p.error(f"--data: unknown source(s) {unknown}; expected generated and/or openacc")
    if args.prior_compare:
        tags.append("generated_pd")
    args.report.mkdir(parents=True, exist_ok=True)
    stem = report_stem(base.algo)
    lines = [
        f"# CORE-RL {base.algo.upper()} on car-following: the paper's section 6.2 study"
        " (CPU config)",
        "",
        f"Produced by `{command.strip()}` (this file is regenerated by it); config"
        f" `{args.config}`. The task, the data sources and the priors: docs/car_following.md.",
        "",
    ]
    skipped = []
    for tag in tags:
        if tag == "openacc":
            if not openacc.is_dir():
                msg = (f"OpenACC data skipped: the folder {_rel(openacc)} is absent (pass"
                       " --openacc DIR).")
                print(msg)
                skipped.append(msg)
                continue
            data = f"openacc:{_rel(openacc)}"
        else:
            data = "generated"
        cfg = build_config(base, tag, data, args.seeds, args.episodes, args.seed)
        rep = sweep_lib.make_env(cfg).data_report
        if tag == "openacc":
            drops = ", ".join(f"{k} {v}" for k, v in rep.dropped.items() if v)
            data_text = (f"`{data}` ({rep.kept} episodes"
                         f" of 100 samples kept out of {rep.windows} windows from"
                         f" {len(rep.files)} files, dropped: {drops};"
                         f" {rep.gap_series_from_positions} of {4 * rep.kept} gap series"
                         f" from E/N positions; kinematic check of the kept episodes:"
                         f" d(gap)/dt against the two cars' speed difference, correlation"
                         f" {rep.kinematics['corr']:.3f}, rms {rep.kinematics['rms']:.2f} m/s;"
                         " drawn uniformly with replacement).")
        else:
            data_text = (f"`generated` (data_seed {cfg.env.params.get('data_seed', 0)},"
                         f" {rep.kept} episodes of 100 samples; kinematic check: correlation"
                         f" {rep.kinematics['corr']:.3f}, rms {rep.kinematics['rms']:.2f} m/s;"
                         " drawn uniformly with replacement).")
        out_dir = args.out / (tag if base.algo == "ddpg" else f"{base.algo}_{tag}")
        if args.reuse and same_sweep(out_dir, cfg):
            print(f"== {tag}: reusing the finished sweep in {out_dir} (same config)")
        else:
            print(f"== {tag}: {data}")
            sweep_lib.write_outputs(sweep_lib.run(cfg), out_dir, argv_list)
        cols = results.read_csv(out_dir / "results.csv")
        meta = json.loads((out_dir / "meta.json").read_text())
        figures = draw_report_figures(cols, args.report, f"{stem}_{tag}")
        safety = f"{stem}_{tag}_safety.png"
        draw_safety_figure(car_summary(cols), args.report / safety)
        lines += section(cfg, meta, cols, tag, data_text, [*figures, safety])
    lines += [f"_{m}_\n" for m in skipped]
    path = args.report / f"{stem}.md"
    write_report(path, "\n".join(lines))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
