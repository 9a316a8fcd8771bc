"""Identification methods on PRBS data from the ZOH of seed 000's Fig. 9 link TFs.

Prints ``name = value`` lines: validation simulation fit [%], validation one-step
RMSE [deg] and fit time [s] of every method, for link 1 and link 2, with white
output noise (std given by --noise-std, deg). Run from the repository root:

    PYTHONPATH=$PWD python benchmarks/identification_link_tf.py
"""
from __future__ import annotations

import argparse

import control
import numpy as np

from orchestrator.identification.compare import METHODS, identify
from orchestrator.identification.data import IoData
from orchestrator.identification.prbs import Prbs

SAMPLE_TIME = 0.01
# seed 000 Fig. 9 [deg/V]
LINK_TFS = {
    "link1": control.tf([154.2, 131.1], [1.0, 6.337, 12.39]),
    "link2": control.tf([-104.6, 433.2], [1.0, 9.846, 41.49]),
}


def link_data(link: str, noise_std: float, seed: int) -> IoData:
    """40 s PRBS (4.5/5.5 V) through the ZOH of the link TF, plus white output noise [deg]."""
    n_samples = 4000
    u = Prbs().voltage(n_samples, SAMPLE_TIME) - 5.0
    zoh = control.sample_system(LINK_TFS[link], SAMPLE_TIME, "zoh")
    y = control.forced_response(zoh, T=SAMPLE_TIME * np.arange(n_samples), U=u).outputs
    return IoData(u, y + np.random.default_rng(seed).normal(0.0, noise_std, n_samples), SAMPLE_TIME)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise-std", type=float, default=0.05, help="output noise std [deg]")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print(f"noise_std_deg = {args.noise_std}")
    for link in LINK_TFS:
        data = link_data(link, args.noise_std, args.seed)
        training, validation = data.split()
        print(f"{link}_output_range_deg = {np.ptp(data.y):.2f}")
        result = identify(training, validation, METHODS)
        for name in METHODS:
            m = result.metrics[name]
            print(f"{link}_{name}_val_sim_fit_pct = {m['val_sim_fit_pct']:.2f}")
            print(f"{link}_{name}_val_one_step_rmse_deg = {m['val_one_step_rmse_deg']:.4f}")
            print(f"{link}_{name}_train_sim_fitness_per_deg2 = {m['train_sim_fitness']:.4g}")
            print(f"{link}_{name}_fit_time_s = {m['fit_time_s']:.3f}")


if __name__ == "__main__":
    main()
