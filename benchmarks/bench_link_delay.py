"""Formation error caused by a degraded link to the leader: delay, packet loss, noise, wind.

Run:  python benchmarks/bench_link_delay.py [--out docs/error-vs-delay.png]

Experiment 1 (120 drones, V from the 200 m cloud), first 50 s, braking law. Followers hear the
leader's state over a link with the given delay and packet-loss probability and extrapolate the
newest packet at constant velocity. Reported: the followers' distance to their slots over
t = 15..50 s, after the initial assembly, while the leader decelerates (mean and 95th percentile,
m), and the time after which every follower stays within 1 m; one line with position noise
(sigma 0.3 m) and wind (1 m/s^2 constant + 0.5 m/s^2 gusts) for scale. Writes the figure.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import numpy as np  # noqa: E402

from swarmshape.analysis.metrics import slot_error  # noqa: E402
from swarmshape.model import resolve_scenario  # noqa: E402
from swarmshape.sim.loop import simulate  # noqa: E402

DELAYS_S = [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0]
LOSSES = [0.0, 0.3]


WINDOW_S = (15.0, 50.0)  # after the initial assembly (10.4 s without faults), leader decelerating until 46.5 s


def measure(overrides):
    # the paper's vehicle (no thrust cone): assembled by t = 15 s, so the deceleration shows the link's effect
    result = simulate(resolve_scenario("exp1", ["duration_s=50.0", "dynamics.thrust_cone=false"] + overrides))
    frames = (result.time >= WINDOW_S[0]) & (result.time <= WINDOW_S[1])
    distance = np.linalg.norm(slot_error(result)[frames], axis=2)
    distance = distance[~np.isnan(distance)]
    return float(distance.mean()), float(np.percentile(distance, 95)), result.summary()["phases"][0]["assembled_s"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/error-vs-delay.png"))
    args = parser.parse_args(argv)
    print(f"{'delay s':>8} {'loss':>5} {'mean error m':>13} {'p95 error m':>12} {'assembled s':>12}")
    curves = {}
    for loss in LOSSES:
        for delay in DELAYS_S:
            mean, p95, assembled = measure([f"link.delay_s={delay}", f"link.loss_probability={loss}"])
            curves.setdefault(loss, []).append((delay, mean, p95))
            shown = "never" if assembled is None else f"{assembled:.1f}"
            print(f"{delay:8.2f} {loss:5.2f} {mean:13.3f} {p95:12.3f} {shown:>12}", flush=True)
    mean, p95, assembled = measure(["link.position_noise_m=0.3", "wind.constant_mps2=[1.0, 0.0, 0.0]", "wind.gust_mps2=0.5"])
    print(f"noise 0.3 m + wind 1 m/s^2 (+0.5 gusts), no delay: mean {mean:.3f} m, p95 {p95:.3f} m")
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for loss, rows in curves.items():
        delays, means, p95s = zip(*rows)
        ax.plot(delays, means, "o-", label=f"mean, packet loss {loss:.0%}")
        ax.plot(delays, p95s, "s--", label=f"95th percentile, packet loss {loss:.0%}")
    ax.set_xlabel("link delay (s)")
    ax.set_ylabel("distance to slot, t = 15..50 s (m)")
    ax.set_title("Experiment 1: formation error vs leader-link delay")
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
