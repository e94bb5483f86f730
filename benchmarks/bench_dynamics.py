"""Drone-steps per second of the rigid-body quadrotor: ours against RotorPy and crazyflow, same machine, same run.

Run:  python benchmarks/bench_dynamics.py [--sizes 1 100 1000 16000] [--budget-s 1.0]

One drone-step is one fixed step of 4 ms (250 Hz) of one quadrotor's rigid-body dynamics with
first-order motors under a held rotor-speed command, by classical RK4:

* ``ours``      — ``swarmshape.sim.dynamics.quadrotor.integrate`` (numba, blocks of 64 drones in
                  SIMD lanes, ``prange`` over blocks), float64, RotorPy's Crazyflie parameters with
                  its full aerodynamics; ``ours+ctrl`` adds the geometric controller and the mixer
                  at every step (``Quadrotor.step``: what a simulation flies);
* ``rotorpy-b`` — RotorPy 3.0.0 ``BatchedMultirotor`` (PyTorch, CPU), ``integrator="rk4"``,
                  ``cmd_motor_speeds``, the same parameters, aero on, float64;
* ``rotorpy``   — RotorPy's ``Multirotor``, one ``solve_ivp`` per drone per step (its default
                  RK45), the loop over drones in Python; measured up to 100 drones;
* ``crazyflow`` — crazyflow 0.4.0 ``Sim`` (JAX on CPU), ``first_principles`` dynamics,
                  ``rotor_vel`` control, ``integrator="rk4"``, ``freq=250``, one world per drone,
                  its Crazyflie ``cf21B_500``, float32 (JAX's default).

Every figure is measured in its own subprocess. "1 core" rows pin the process to one CPU and
one thread (numba, torch, XLA's Eigen pool), so the ratios are per core; ``ours`` is also run on
both cores. A simulator that does not install or run is reported as skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

INNER_STEP_S = 0.004
STEPS_PER_CALL = 25  # one 0.1 s control period
SIMULATORS = ("ours", "ours+ctrl", "rotorpy-b", "rotorpy", "crazyflow")
SCALAR_ROTORPY_LIMIT = 100


def _measure(run_call, drone_steps_per_call: int, budget_s: float) -> float:
    """Drone-steps per second of ``run_call`` after warm-up calls, over about ``budget_s`` seconds.

    Three warm-up calls: crazyflow's jitted step compiles twice (its data changes type after the first).
    """
    for _ in range(3):
        run_call()
    calls, start = 0, time.perf_counter()
    while True:
        run_call()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= budget_s:
            return calls * drone_steps_per_call / elapsed


def _ours(n: int, budget_s: float, closed_loop: bool) -> float:
    from rotorpy.vehicles.crazyflie_params import quad_params

    from swarmshape.sim.dynamics.quadrotor import Quadrotor, integrate
    from swarmshape.sim.dynamics.quadrotor_params import RigidQuadrotorParams

    params = RigidQuadrotorParams.from_rotorpy(quad_params)
    rng = np.random.default_rng(0)
    quadrotor = Quadrotor(params, inner_step_s=INNER_STEP_S)
    state = quadrotor.hover_state(rng.normal(0, 100, (n, 3)))
    if closed_loop:
        accel = rng.normal(0, 2, (n, 3))
        return _measure(lambda: quadrotor.step(state, accel), n * STEPS_PER_CALL, budget_s)
    command = params.hover_rotor_speed_radps * (1 + rng.normal(0, 0.01, (n, 4)))
    return _measure(lambda: integrate(state, command, params, STEPS_PER_CALL * INNER_STEP_S, substeps=STEPS_PER_CALL),
                    n * STEPS_PER_CALL, budget_s)


def _rotorpy_batched(n: int, budget_s: float) -> float:
    import torch
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams

    device = torch.device("cpu")
    params = BatchedMultirotorParams([quad_params] * n, n, device)
    hover = float(np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"])))
    state = {"x": torch.zeros(n, 3, dtype=torch.double), "v": torch.zeros(n, 3, dtype=torch.double),
             "q": torch.tensor([[0.0, 0.0, 0.0, 1.0]] * n, dtype=torch.double),
             "w": torch.zeros(n, 3, dtype=torch.double), "wind": torch.zeros(n, 3, dtype=torch.double),
             "rotor_speeds": torch.full((n, 4), hover, dtype=torch.double)}
    vehicle = BatchedMultirotor(params, n, state, device, control_abstraction="cmd_motor_speeds", aero=True,
                                integrator="rk4")
    command = {"cmd_motor_speeds": torch.full((n, 4), hover, dtype=torch.double) * 1.01}
    return _measure(lambda: vehicle.step(state, command, INNER_STEP_S), n, budget_s)


def _rotorpy_scalar(n: int, budget_s: float) -> float:
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    hover = float(np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"])))
    initial = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
               "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    vehicle = Multirotor(quad_params, initial_state=initial, aero=True)
    states = [dict(initial) for _ in range(n)]
    control = {"cmd_motor_speeds": np.full(4, hover * 1.01)}
    return _measure(lambda: [vehicle.step(s, control, INNER_STEP_S) for s in states], n, budget_s)


def _crazyflow(n: int, budget_s: float) -> float:
    import warnings

    import jax
    from crazyflow.sim import Sim

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Sim(n_worlds=n, n_drones=1, dynamics="first_principles", control="rotor_vel", integrator="rk4",
                  freq=round(1 / INNER_STEP_S), device="cpu")
    sim.rotor_vel_control(np.full((n, 1, 4), 15900.0, dtype=np.float32))  # about hover for cf21B_500, RPM

    def call():
        sim.step(STEPS_PER_CALL)
        jax.block_until_ready(sim.data.states.pos)

    return _measure(call, n * STEPS_PER_CALL, budget_s)


def _worker(simulator: str, n: int, budget_s: float) -> None:
    if simulator in ("ours", "ours+ctrl"):
        rate = _ours(n, budget_s, closed_loop=simulator == "ours+ctrl")
    elif simulator == "rotorpy-b":
        import torch
        torch.set_num_threads(int(os.environ.get("BENCH_THREADS", "1")))
        rate = _rotorpy_batched(n, budget_s)
    elif simulator == "rotorpy":
        rate = _rotorpy_scalar(n, budget_s)
    else:
        rate = _crazyflow(n, budget_s)
    print(json.dumps({"drone_steps_per_s": rate}))


def _run(simulator: str, n: int, threads: int, budget_s: float) -> float | str:
    """One measurement in a fresh process, ``threads`` threads, pinned to that many CPUs."""
    environment = dict(os.environ, BENCH_THREADS=str(threads), NUMBA_NUM_THREADS=str(threads),
                       OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    if threads == 1:
        environment["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    command = [sys.executable, __file__, "--worker", simulator, str(n), str(budget_s)]
    if threads == 1 and sys.platform.startswith("linux"):
        command = ["taskset", "-c", "0"] + command
    try:
        done = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=900)
    except subprocess.TimeoutExpired:
        return "timeout"
    for line in reversed(done.stdout.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)["drone_steps_per_s"]
    last = (done.stderr.strip().splitlines() or ["failed"])[-1]
    return "skipped: " + last[:70]


def _ratio(ours, theirs) -> str:
    return f"{ours / theirs:>11,.0f}x" if isinstance(ours, float) and isinstance(theirs, float) else f"{'-':>12}"


def _format(rate) -> str:
    return f"{rate:>12,.0f}" if isinstance(rate, float) else f"{'-':>12}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000, 16000])
    parser.add_argument("--budget-s", type=float, default=1.0, help="timed seconds per figure")
    parser.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        _worker(args.worker[0], int(args.worker[1]), float(args.worker[2]))
        return
    print(f"drone-steps/s, one step = {INNER_STEP_S * 1e3:g} ms of RK4 rigid body + motors; 1 core unless marked")
    header = (f"{'drones':>7} {'ours':>12} {'ours 2 cores':>12} {'ours+ctrl':>12} {'rotorpy-b':>12} {'rotorpy':>12}"
              f" {'crazyflow':>12} {'x rotorpy-b':>12} {'x crazyflow':>12}")
    print(header)
    notes, results = set(), {}
    for n in args.sizes:
        row = {"ours": _run("ours", n, 1, args.budget_s), "ours2": _run("ours", n, 2, args.budget_s),
               "ctrl": _run("ours+ctrl", n, 1, args.budget_s), "rotorpy-b": _run("rotorpy-b", n, 1, args.budget_s),
               "rotorpy": _run("rotorpy", n, 1, args.budget_s) if n <= SCALAR_ROTORPY_LIMIT else "not run",
               "crazyflow": _run("crazyflow", n, 1, args.budget_s)}
        results[n] = row
        notes.update(f"{key}: {value}" for key, value in row.items() if isinstance(value, str) and value != "not run")
        ratio = {key: _ratio(row["ours"], row[key]) for key in ("rotorpy-b", "crazyflow")}
        print(f"{n:>7} {_format(row['ours'])} {_format(row['ours2'])} {_format(row['ctrl'])}"
              f" {_format(row['rotorpy-b'])} {_format(row['rotorpy'])} {_format(row['crazyflow'])}"
              f" {ratio['rotorpy-b']} {ratio['crazyflow']}")
    for note in sorted(notes):
        print("  " + note)
    largest = max(args.sizes)
    closed = _run("ours+ctrl", largest, 2, args.budget_s)
    if isinstance(closed, float):
        per_second = largest / INNER_STEP_S / closed
        print(f"{largest:,} quadrotors, controller + mixer + RK4 at {1 / INNER_STEP_S:g} Hz on both cores: "
              f"{closed:,.0f} drone-steps/s = {per_second:.3f} s of computing per simulated second")


if __name__ == "__main__":
    main()
