"""sim's subcommands: `simulate` and `bench`."""

from __future__ import annotations

import argparse
import json

MAX_BENCH_REPEATS = 1000  # evaluations per environment: a thousand is an hour or more already


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from evorobogami.sim.environments import ENVIRONMENT_NAMES, TASK_ENVIRONMENTS, VARIANT_NAMES

    simulate = subparsers.add_parser("simulate", help="simulate a design and print its fitness")
    simulate.add_argument("design", help="design JSON file")
    simulate.add_argument("--env", choices=ENVIRONMENT_NAMES + VARIANT_NAMES, default="ground",
                          help="environment (default: ground; sine-smooth and valley-wide are the earlier shapes)")
    simulate.add_argument("--json", action="store_true", help="print one JSON object instead of a sentence")
    simulate.add_argument("--duration", type=float, default=None, help="simulated seconds (default: 30)")
    simulate.set_defaults(handler=run_simulate)

    bench = subparsers.add_parser("bench", help="benchmark the simulator (us per step, evaluations per second)")
    bench.add_argument("--repeats", type=int, default=3,
                       help=f"evaluations per environment, 1-{MAX_BENCH_REPEATS} (default: 3)")
    bench.add_argument("--env", choices=ENVIRONMENT_NAMES, action="append", help="only these environments")
    bench.add_argument("--physics", action="store_true", help="also compare the collision detectors")
    bench.add_argument("--workload", action="store_true",
                       help=f"the H0 initial population + the neutral robot on {', '.join(TASK_ENVIRONMENTS)}: "
                            "old terrains against new in one run (about 4 min of one core)")
    bench.add_argument("--workload-size", type=int, default=30, metavar="N",
                       help="random genomes in the workload (default: 30)")
    bench.set_defaults(handler=run_bench)


def run_simulate(args: argparse.Namespace) -> int:
    from evorobogami.sim.design import load_design
    from evorobogami.sim.errors import SimError
    from evorobogami.sim.simulation import DURATION_S, simulate

    design = load_design(args.design)
    duration = DURATION_S if args.duration is None else args.duration
    if not 0 < duration <= 600:
        raise SimError(f"--duration must be in (0, 600] seconds, got {duration}")
    result = simulate(design, args.env, duration_s=duration)
    if args.json:
        print(json.dumps(result.summary().to_json()))
    elif result.failed:
        print(f"{args.env}: failed evaluation ({result.reason}) after {result.sim_seconds:.2f} s")
    else:
        fell = " (fell off the edge)" if result.fell_off else ""
        print(f"{args.env}: fitness {result.fitness:.4f} m (dx {result.dx:.4f} m, dy {result.dy:.4f} m){fell}")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    from evorobogami.sim.bench import print_benchmark

    if not 1 <= args.repeats <= MAX_BENCH_REPEATS:
        from evorobogami.sim.errors import SimError

        raise SimError(f"--repeats must be in [1, {MAX_BENCH_REPEATS}], got {args.repeats}")
    if args.workload:
        from evorobogami.sim.bench import print_workload
        from evorobogami.sim.errors import SimError

        if not 1 <= args.workload_size <= 1000:
            raise SimError(f"--workload-size must be in [1, 1000], got {args.workload_size}")
        print_workload(environments=args.env, count=args.workload_size)
        return 0
    print_benchmark(environments=args.env, repeats=args.repeats, physics_choices=args.physics)
    return 0
