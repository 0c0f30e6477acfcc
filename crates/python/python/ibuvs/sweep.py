"""``testbed sweep`` on Ray: the same grid / Monte Carlo specification, one Ray task per run, the
same CSV.

The specification is parsed and the runs prepared by the testbed's own Rust code
(:class:`ibuvs.SweepPlan`: ``SweepSpec::from_args`` and ``SweepSpec::prepare``), each task runs
its run as ``testbed sweep``'s worker pool does (``study::run_one``: finiteness guard, run
timeout, Rerun off) and returns its CSV line (``study::sweep_csv_row``), so the rows are those of
``testbed sweep`` (up to the wall-clock columns ``wall_s`` and ``real_time_factor``).

The tasks run on whatever cluster :func:`ray.init` finds: a local one by default, the cluster at
``RAY_ADDRESS`` when it is set (``ray start --head`` on one machine, ``ray start
--address=HEAD:6379`` on the others, then ``RAY_ADDRESS=HEAD:6379 python -m ibuvs.sweep ...``).
Every node needs this package installed from the same repository.

Command line (the flags of ``testbed sweep``)::

    python -m ibuvs.sweep --scenario eth_cam2 --param k_y=10,14 --monte-carlo 4 \\
        --camera-sigma-m 0.01 --duration 5 --csv out/sweep_eth_cam2.csv
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from ibuvs._ibuvs import SweepPlan, param_keys, repo_root

__all__ = ["plan", "run", "main", "WALL_CLOCK_COLUMNS"]

#: CSV columns that measure the machine, not the run.
WALL_CLOCK_COLUMNS = ("wall_s", "real_time_factor")


def plan(
    scenario: str,
    params: Sequence[str] = (),
    monte_carlo: int | None = None,
    camera_sigma_m: float | None = None,
    camera_sigma_rad: float | None = None,
    noise_px: float | None = None,
    prior_scale: float | None = None,
    duration: float | None = None,
    run_timeout: float | None = None,
) -> SweepPlan:
    """The sweep ``testbed sweep`` would run with these flags (``params``: ``"KEY=V1,V2,..."``)."""
    return SweepPlan(
        scenario,
        list(params),
        monte_carlo=monte_carlo,
        camera_sigma_m=camera_sigma_m,
        camera_sigma_rad=camera_sigma_rad,
        noise_px=noise_px,
        prior_scale=prior_scale,
        duration=duration,
        run_timeout=run_timeout,
    )


def _run_one(p: SweepPlan, index: int) -> str:
    return p.run(index)


def run(
    sweep: SweepPlan,
    csv: str | os.PathLike[str] | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = True,
) -> list[str]:
    """Runs every run of ``sweep`` as a Ray task and writes the CSV (default
    ``out/sweep_NAME.csv`` under the repository root; ``csv=False`` writes none); returns the
    lines, header first. Ray is started with ``ray.init(address=address, num_cpus=num_cpus)``
    unless it already is (``address=None`` honours ``RAY_ADDRESS``, else starts a local one)."""
    import ray

    if not ray.is_initialized():
        kwargs = {"address": address} if address else {}
        if num_cpus is not None and not (address or os.environ.get("RAY_ADDRESS")):
            kwargs["num_cpus"] = num_cpus
        # The workers find the scenarios where the driver does (a cluster's nodes need the
        # repository at the same path, or IBUVS_ROOT set there).
        kwargs["runtime_env"] = {"env_vars": {"IBUVS_ROOT": os.environ.get("IBUVS_ROOT", repo_root())}}
        ray.init(**kwargs, log_to_driver=False)
    task = ray.remote(num_cpus=1)(_run_one)
    ref = ray.put(sweep)
    pending = [task.remote(ref, i) for i in range(len(sweep))]
    t0 = time.perf_counter()
    if progress:
        done = 0
        left = list(pending)
        while left:
            ready, left = ray.wait(left, num_returns=1)
            done += len(ready)
            print(f"\r{done}/{len(pending)} runs  {time.perf_counter() - t0:.1f} s", end="", file=sys.stderr)
        print(file=sys.stderr)
    rows = ray.get(pending)
    lines = [sweep.header, *rows]
    if csv is not False:
        path = Path(csv) if csv is not None else Path(repo_root()) / "out" / f"sweep_{sweep.name}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(lines))
        if progress:
            print(f"sweep of {sweep.name}: {len(rows)} runs on Ray; CSV: {path}", file=sys.stderr)
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ibuvs.sweep``: the flags of ``testbed sweep`` (less ``--jobs``: Ray places the
    tasks), plus ``--address`` and ``--num-cpus`` for ``ray.init``."""
    ap = argparse.ArgumentParser(prog="python -m ibuvs.sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("-s", "--scenario", required=True, help="scenario name (scenarios/NAME.toml) or path")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2,...",
                    help=f"a grid parameter (repeat for a Cartesian product); keys: {', '.join(param_keys())}")
    ap.add_argument("--monte-carlo", type=int, metavar="N", help="Monte Carlo runs per grid point")
    ap.add_argument("--camera-sigma-m", type=float, metavar="S")
    ap.add_argument("--camera-sigma-rad", type=float, metavar="R")
    ap.add_argument("--noise-px", type=float, metavar="P")
    ap.add_argument("--prior-scale", type=float, metavar="F")
    ap.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration (s)")
    ap.add_argument("--run-timeout", type=float, metavar="S",
                    help="wall-clock limit per run (s); 0 for none (default: 60 s + 10 x the duration)")
    ap.add_argument("--csv", metavar="FILE", help="CSV output (default: out/sweep_NAME.csv)")
    ap.add_argument("--address", help="Ray cluster address (default: RAY_ADDRESS, else a local Ray)")
    ap.add_argument("--num-cpus", type=int, help="CPUs of a local Ray (default: all)")
    a = ap.parse_args(argv)
    if (a.camera_sigma_m is not None or a.camera_sigma_rad is not None) and a.monte_carlo is None:
        ap.error("--camera-sigma-m / --camera-sigma-rad require --monte-carlo")
    sweep = plan(a.scenario, a.param, a.monte_carlo, a.camera_sigma_m, a.camera_sigma_rad,
                 a.noise_px, a.prior_scale, a.duration, a.run_timeout)
    run(sweep, csv=a.csv, address=a.address, num_cpus=a.num_cpus)
    return 0


if __name__ == "__main__":
    sys.exit(main())
