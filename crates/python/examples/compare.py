"""eth_cam2 three ways: the Rust IBUVS-F in the Rust loop, the same Rust controller called through
the Python boundary (ibuvs.RustController), and the NumPy Broyden IBVS of ibvs.py.
Run: python compare.py [duration_s]"""

import sys
import time

import ibuvs
from ibvs import BroydenIBVS

duration = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
runs = {
    "IBUVS-F (Rust loop)": None,
    "IBUVS-F via Python": ibuvs.RustController("eth_cam2"),
    "Broyden IBVS (NumPy)": BroydenIBVS,
}
print(f"eth_cam2, {duration} s: convergent time (avg error < 10 px), final and RMS error, wall time")
for label, controller in runs.items():
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": duration}, controller=controller)
    t0 = time.perf_counter()
    s = sim.run()
    wall = time.perf_counter() - t0
    ct = s["convergent_time_s"]
    print(
        f"  {label:<22} {s['controller']:<22} convergent {'never' if ct is None else f'{ct:.3f} s':>8}"
        f"  final {s['final_error_px']:7.3f} px  RMS {s['rms_error_px']:7.3f} px  {wall:6.2f} s wall"
    )
