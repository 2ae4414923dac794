"""Validation of the SPH core against experiment.

    python -m swarm_env.physics.validate dam_break --json [--png PATH] [--dx 0.03]
    python -m swarm_env.physics.validate dam_break --convergence --json [--dxs 0.06,0.03,0.015]

dam_break: a water column L wide and 2L high (L = 1 m) collapses under gravity in a 4 x 4 m
tank (the setup of PySPH's dam_break_2d). The surge front Z (the right edge of the
foremost particle, x_max + dx/2) over L is compared, as a function of T = t sqrt(2 g / L),
with the experiment of Koshizuka & Oka (1996) for 0 < T <= 2.5; the error is the mean of
|Z_sim - Z_exp| / Z_exp over the experimental points (the simulated front is interpolated
linearly in time). Gravity is the body force; the same kernels, walls and integrator as
the environment; c0 = 10 sqrt(2 g 2L), ten times the largest free-fall speed.

--convergence runs the dam break at each spacing of --dxs (successive ones in a constant
ratio r, default 0.06, 0.03, 0.015) and reports, besides each run's error against the
experiment, the self-convergence of the front: d_k = mean over T in [0, T_max] of
|Z_k(T) - Z_{k+1}(T)| / L between successive resolutions, the observed order
p_k = log(d_k / d_{k+1}) / log r for each triple, and, where p > 0, the Richardson
extrapolation Z_inf = Z_n + (Z_n - Z_{n-1}) / (r^p - 1) of the finest pair with its error
against the experiment: how far the converged front would stand from it.
"""

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from swarm_env.physics.solver import PhysicsConfig, lattice_block, step_swarms

GRAVITY = 9.81
T_MAX = 2.5
# Koshizuka & Oka, Nucl. Sci. Eng. 123, 421-434 (1996), DOI 10.13182/NSE96-A24205: surge
# front Z/L against T = t sqrt(2g/L), read off the published plot (the project's
# shared/data/dam_break_koshizuka_oka.csv, kept here so an installed package can validate;
# tests/physics/data holds a copy of the CSV and the tests check this table against it).
EXPERIMENT_T = (0.000, 0.381, 0.769, 1.153, 1.537, 1.935, 2.323, 2.719, 3.096)
EXPERIMENT_Z = (1.000, 1.111, 1.252, 1.505, 1.892, 2.241, 2.615, 3.003, 3.624)


def load_experiment(path=None):
    """Koshizuka & Oka (1996) surge front (T, Z/L) arrays; from a CSV with columns T,Z_over_L if given."""
    if path is None:
        return np.array(EXPERIMENT_T), np.array(EXPERIMENT_Z)
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    header = [c.strip() for c in lines[0].split(",")]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return rows[:, header.index("T")], rows[:, header.index("Z_over_L")]


def dam_break_start(dx=0.03):
    """The dam break at rest: the water column 1 x 2 (rounded to whole spacings dx) in the 4 x 4
    tank, under gravity. Returns (cfg, pos, vel, field, width): PhysicsConfig (c0 ten times the
    fastest surge speed, no drag), float64 (1, N, 2) positions [m] and zero velocities, the
    (1, 1, 1, 2) gravity field [m/s^2] and the column's width L [m]."""
    column = 1.0
    nx = max(1, round(column / dx))
    ny = max(1, round(2.0 * column / dx))
    width = nx * dx  # L: the column the particles actually fill
    cfg = PhysicsConfig(box_width=4.0, box_height=4.0, dx=dx, c0=10.0 * math.sqrt(2.0 * GRAVITY * 2.0 * width),
                        drag=0.0, max_body_accel=GRAVITY)
    pos = lattice_block(nx, ny, dx)[None].copy()
    field = np.zeros((1, 1, 1, 2))
    field[..., 1] = -GRAVITY
    return cfg, pos, np.zeros_like(pos), field, width


def dam_break(dx=0.03, t_max=T_MAX, samples_per_unit_t=20, experiment=None):
    """Run the dam break and compare it with the experiment. Returns a JSON-ready dict.

    dx: particle spacing [m]; t_max: last T = t sqrt(2g/L); samples_per_unit_t: front
    samples per unit of T; experiment: (T, Z/L) arrays, default the Koshizuka & Oka table above.
    """
    cfg, pos, vel, field, width = dam_break_start(dx)
    t_scale = math.sqrt(2.0 * GRAVITY / width)  # T = t * t_scale
    n_total = int(math.ceil(t_max / t_scale / cfg.dt))
    n_chunk = max(1, int(round(1.0 / samples_per_unit_t / t_scale / cfg.dt)))
    times = [0.0]
    fronts = [(pos[0, :, 0].max() + 0.5 * dx) / width]
    steps = 0
    pairs = 0
    start = time.perf_counter()
    while steps < n_total:
        n = min(n_chunk, n_total - steps)
        pairs += step_swarms(pos, vel, field, cfg, n)
        steps += n
        times.append(steps * cfg.dt * t_scale)
        fronts.append((pos[0, :, 0].max() + 0.5 * dx) / width)
    seconds = time.perf_counter() - start
    t_exp, z_exp = experiment if experiment is not None else load_experiment()
    keep = (t_exp > 0) & (t_exp <= t_max)
    z_sim = np.interp(t_exp[keep], times, fronts)
    rel = np.abs(z_sim - z_exp[keep]) / z_exp[keep]
    return {
        "case": "dam_break",
        "T": [round(t, 6) for t in times],
        "front": [round(float(z), 6) for z in fronts],
        "T_experiment": t_exp[keep].tolist(),
        "front_experiment": z_exp[keep].tolist(),
        "front_at_experiment": [round(float(z), 6) for z in z_sim],
        "rel_error": [round(float(e), 6) for e in rel],
        "mean_rel_error": float(rel.mean()),
        "max_rel_error": float(rel.max()),
        "particles": int(pos.shape[1]),
        "steps": steps,
        "dt": cfg.dt,
        "dx": dx,
        "column_width": width,
        "pair_evaluations": int(pairs),
        "seconds": seconds,
        "particle_steps_per_s": pos.shape[1] * steps / seconds,
        "finite": bool(np.isfinite(pos).all() and np.isfinite(vel).all()),
        "final_positions": pos[0],
    }


def convergence(dxs=(0.06, 0.03, 0.015), t_max=T_MAX, samples_per_unit_t=20):
    """Dam break at each spacing of dxs (coarse to fine, constant ratio) and the front's
    self-convergence (see the module docstring). Returns a JSON-ready dict."""
    dxs = tuple(float(d) for d in dxs)
    if len(dxs) < 2 or any(d <= 0 for d in dxs) or any(a <= b for a, b in zip(dxs, dxs[1:])):
        raise ValueError(f"dxs must be two or more decreasing spacings > 0, got {dxs!r}")
    ratios = [a / b for a, b in zip(dxs, dxs[1:])]
    if max(ratios) - min(ratios) > 1e-9 * max(ratios):
        raise ValueError(f"successive spacings must share one refinement ratio, got ratios {ratios}")
    ratio = ratios[0]
    runs = [dam_break(dx, t_max, samples_per_unit_t) for dx in dxs]
    grid = np.linspace(0.0, t_max, int(round(t_max * samples_per_unit_t)) + 1)
    fronts = [np.interp(grid, r["T"], r["front"]) for r in runs]
    diffs = [float(np.mean(np.abs(a - b))) for a, b in zip(fronts, fronts[1:])]
    orders = [float(math.log(a / b) / math.log(ratio)) if a > 0 and b > 0 else None
              for a, b in zip(diffs, diffs[1:])]
    result = {
        "case": "dam_break_convergence",
        "dx": list(dxs),
        "refinement_ratio": ratio,
        "particles": [r["particles"] for r in runs],
        "steps": [r["steps"] for r in runs],
        "seconds": [r["seconds"] for r in runs],
        "mean_rel_error": [r["mean_rel_error"] for r in runs],
        "max_rel_error": [r["max_rel_error"] for r in runs],
        "front_at_experiment": [r["front_at_experiment"] for r in runs],
        "T_experiment": runs[0]["T_experiment"],
        "front_experiment": runs[0]["front_experiment"],
        "front_difference": diffs,
        "observed_order": orders,
    }
    if orders and orders[-1] is not None and orders[-1] > 0:
        p = orders[-1]
        z_exp = np.array(runs[0]["front_experiment"])
        fine = np.array(runs[-1]["front_at_experiment"])
        coarse = np.array(runs[-2]["front_at_experiment"])
        extrapolated = fine + (fine - coarse) / (ratio ** p - 1.0)
        rel = np.abs(extrapolated - z_exp) / z_exp
        result["extrapolated_front_at_experiment"] = [round(float(z), 6) for z in extrapolated]
        result["extrapolated_mean_rel_error"] = float(rel.mean())
        result["extrapolated_signed_rel_error"] = [round(float(e), 6) for e in (extrapolated - z_exp) / z_exp]
    return result


def save_plot(result, path):
    """Front Z/L against T, simulation and experiment, as a PNG at path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_exp, z_exp = load_experiment()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax.plot(result["T"], result["front"], "-", label=f"swarm_env SPH ({result['particles']} particles)")
    ax.plot(t_exp, z_exp, "o", label="Koshizuka & Oka 1996")
    ax.axvline(T_MAX, color="0.7", lw=0.8)
    ax.set_xlabel("T = t sqrt(2g/L)")
    ax.set_ylabel("Z / L")
    ax.set_title(f"dam break surge front, mean rel. error {100 * result['mean_rel_error']:.1f} %")
    ax.legend()
    final = result["final_positions"]
    ax2.scatter(final[:, 0], final[:, 1], s=1)
    ax2.set_xlim(0, 4)
    ax2.set_ylim(0, 4)
    ax2.set_aspect("equal")
    ax2.set_title(f"particles at T = {result['T'][-1]:.2f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


CASES = {"dam_break": dam_break}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("case", choices=sorted(CASES))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--png", type=Path, help="save a plot of the front against the experiment")
    parser.add_argument("--dx", type=float, default=0.03, help="particle spacing [m]")
    parser.add_argument("--convergence", action="store_true",
                        help="run the spacings of --dxs and report the front's self-convergence")
    parser.add_argument("--dxs", default="0.06,0.03,0.015",
                        help="comma-separated decreasing spacings for --convergence [m]")
    args = parser.parse_args(argv)
    if args.convergence:
        try:
            result = convergence(tuple(float(d) for d in args.dxs.split(",")))
        except ValueError as err:
            parser.error(str(err))
        if args.json:
            print(json.dumps(result))
        else:
            for k, dx in enumerate(result["dx"]):
                print(f"dx = {dx}: {result['particles'][k]} particles, mean relative error "
                      f"{100 * result['mean_rel_error'][k]:.2f} %")
            print(f"front differences {result['front_difference']}, observed orders {result['observed_order']}")
        return
    result = CASES[args.case](dx=args.dx)
    if args.png:
        save_plot(result, args.png)
    result.pop("final_positions")
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.case}: mean relative error {100 * result['mean_rel_error']:.2f} % "
              f"(max {100 * result['max_rel_error']:.2f} %), {result['particles']} particles, "
              f"{result['steps']} steps in {result['seconds']:.1f} s")


if __name__ == "__main__":
    main()
