"""Classic IBVS in NumPy, calibration-free, as a Python controller of the testbed.

q̇_r = Ĵ⁺ (ẏ_d − λ (y − y_d)) with Ĵ the image Jacobian (px/rad), started from the controller's
prior (``Kinematics.prior_image_jacobian``: the nominal 700 px camera at its believed placement,
never the true camera) and corrected online by Broyden's rank-one update on each new frame,
Ĵ += β (Δy − Ĵ Δq) Δqᵀ / ΔqᵀΔq (Δq between the capture times of two frames); the torque is
τ = ĝ(q) + K_d (s + k_i ∫s dt), s = q̇_r − q̇, a PI joint-velocity loop on the gravity ĝ of the
dynamics prior (the integral takes up the prior's gravity error). Run: python ibvs.py [scenario]
"""

import sys

import numpy as np

import ibuvs


class BroydenIBVS:
    name = "Broyden IBVS"

    def __init__(self, kin, lam=1.5, kd=(25, 25, 25, 4, 4, 4), ki=5.0, beta=0.3, mu=2.0):
        self.kin, self.lam, self.kd, self.ki, self.beta, self.mu = kin, lam, np.asarray(kd, float), ki, beta, mu
        self.vmax = 0.5 * kin.velocity_limits
        self.reset()

    def reset(self):
        self.J, self.hist, self.frame, self.integral = None, [], None, 0.0  # frame: (y, q at capture)

    def update(self, inp):
        q, y, vis = inp.q, inp.pixels, inp.visible
        if self.J is None:
            self.J = self.kin.prior_image_jacobian(q)
        self.hist = self.hist[-200:] + [(inp.t, q.copy())]
        if inp.new_frame and vis.all():  # Broyden on measured frames only, q at capture time
            t_cap = inp.t - inp.pixel_age
            q_cap = min(self.hist, key=lambda h: abs(h[0] - t_cap))[1]
            if self.frame is not None:
                dy, dq = (y - self.frame[0]).ravel(), q_cap - self.frame[1]
                if dq @ dq > 1e-8:
                    self.J += self.beta * np.outer(dy - self.J @ dq, dq) / (dq @ dq)
            self.frame = (y.copy(), q_cap)
        rows = np.repeat(vis, 2)
        e = (y - inp.desired["y"])[vis].ravel()
        J = self.J[rows]
        v = inp.desired["dy"][vis].ravel() - self.lam * e
        dq_r = np.linalg.solve(J.T @ J + self.mu**2 * np.eye(len(q)), J.T @ v) if vis.any() else 0 * q
        dq_r *= min(1.0, np.min(self.vmax / (np.abs(dq_r) + 1e-12)))  # keep the direction
        s = dq_r - inp.dq
        self.integral = self.integral + s * inp.dt
        return self.kin.prior_gravity(q) + self.kd * (s + self.ki * self.integral)


if __name__ == "__main__":
    scenario = sys.argv[1] if len(sys.argv) > 1 else "eth_cam2"
    sim = ibuvs.Simulation(scenario, overrides={"duration": 10.0}, controller=BroydenIBVS)
    sim.run()
    print(sim.render_summary())
