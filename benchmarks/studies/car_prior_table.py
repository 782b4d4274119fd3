"""Measure the car-following priors and print the markdown table of docs/car_following.md.

    python benchmarks/studies/car_prior_table.py         # about a minute on 2 CPU cores
    python benchmarks/studies/car_prior_table.py --openacc ../shared/data/openacc-zalazone-human
    python benchmarks/studies/car_prior_table.py --episodes 4 --out DIR  # seconds

Per prior ("bang_bang", "pd" with its defaults), data source and follower mode: the
return of the prior alone over ``--episodes`` episodes drawn with
``jax.random.split(jax.random.PRNGKey(0), E)`` (the same draws for every row of a data
source), collisions per episode, the share of episodes with a collision, fuel
(``sum |v4| max(a, 0)``) and the mean of the per-episode minimum front/back headways.
The generator's statistics (speeds, accelerations, headways) are printed first.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax
import numpy as np

import envs_jax
from benchmarks import common
from corerl_jax.priors import car_following as car_priors
from envs_jax import car_data as cd


def generator_stats(episodes: np.ndarray) -> str:
    """Markdown lines on the speeds, accelerations and headways of ``[N, 100, 15]``."""
    x = episodes[..., list(cd.POSITION_COLUMNS)]
    v = episodes[..., list(cd.SPEED_COLUMNS)]
    a = episodes[..., list(cd.ACCEL_COLUMNS)]
    h = x[..., :-1] - x[..., 1:]
    q = lambda arr: ", ".join(f"{p}%: {np.percentile(arr, p):.2f}"  # noqa: E731
                              for p in (0, 1, 50, 99, 100))
    return "\n".join([
        f"- episodes: {len(episodes)}",
        f"- speed (m/s): mean {v.mean():.2f}, std {v.std():.2f}; percentiles {q(v)}",
        f"- acceleration (m/s^2): std {a.std():.2f}, |a| > 3: {np.mean(np.abs(a) > 3):.1%};"
        f" percentiles {q(a)}",
        f"- headway (m): percentiles {q(h)}; < 10 m: {np.mean(h < 10):.1%}",
    ])


def prior_rows(data: str, label: str, n_episodes: int) -> list[str]:
    keys = jax.random.split(jax.random.PRNGKey(0), n_episodes)
    rows = []
    for follower in ("replay", "reactive"):
        env = envs_jax.make("car_following", data=data, follower=follower)
        for kind in car_priors.KINDS:
            m = car_priors.evaluate_prior(env, car_priors.make_car_prior(kind), keys)
            m = {k: np.asarray(v) for k, v in m.items()}
            rows.append(
                f"| {kind} | {label} | {follower} | {m['return'].mean():.0f} ±"
                f" {m['return'].std():.0f} | {m['collisions'].mean():.3f} |"
                f" {np.mean(m['collisions'] > 0):.1%} | {m['fuel'].mean():.0f} |"
                f" {m['min_front_headway'].mean():.1f} / {m['min_back_headway'].mean():.1f} |")
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--openacc", type=Path, default=None,
                    help="folder or file of OpenACC CSVs (rows for the real data)")
    ap.add_argument("--out", type=Path, help="also write what is printed to"
                    " OUT/car_prior_table.md")
    args = ap.parse_args(argv)
    with common.tee(args.out, "car_prior_table.md"):
        tables(args)


def tables(args) -> None:
    episodes, _ = cd.load_episodes("generated")
    print("Generated data (seed 0):\n")
    print(generator_stats(episodes))
    print()
    print("| prior | data | follower | return (mean ± std) | collisions / episode |"
          " episodes with a collision | fuel | min front / back headway (m) |")
    print("|---|---|---|---|---|---|---|---|")
    lines = prior_rows("generated", "generated", args.episodes)
    if args.openacc is not None:
        _, report = cd.load_openacc(args.openacc)
        lines += prior_rows(f"openacc:{args.openacc}", f"OpenACC ({report.kept} ep.)",
                            args.episodes)
    print("\n".join(lines))
    if args.openacc is not None:
        print(f"\n{report.summary()}")


if __name__ == "__main__":
    main()
