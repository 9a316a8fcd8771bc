"""Cost of one STR-PP controller sample (RLS + design + control law), both RLS forms, one run."""
import time

import numpy as np

from fmus.str_pp_controller.str_pp import TABLE1_THETA, StrPpController

N_STEPS = 20000


def step_cost_us(rls_form: str) -> float:
    controller = StrPpController(initial_theta=TABLE1_THETA["link1"], rls_form=rls_form)
    k = np.arange(N_STEPS)
    reference = 4.0 * np.sin(0.02 * k)
    measured = 2.0 * np.sin(0.021 * k) + 0.01 * np.random.default_rng(0).normal(size=N_STEPS)
    start = time.perf_counter()
    for w, y in zip(reference.tolist(), measured.tolist()):
        controller.step(w, y)
    return (time.perf_counter() - start) / N_STEPS * 1e6


if __name__ == "__main__":
    covariance = step_cost_us("covariance")
    ud = step_cost_us("ud")
    print(f"str_pp_step_covariance_us = {covariance:.1f}")
    print(f"str_pp_step_ud_us = {ud:.1f}")
    print(f"str_pp_step_ud_over_covariance = {ud / covariance:.2f}")
