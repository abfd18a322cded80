#!/usr/bin/env python3
"""Replays a scenario written by the Rust test through filterpy's ExtendedKalmanFilter and
checks ugvdata's planar EKF state and covariance after every step to 1e-9 relative.

The scenario file holds x0, P0, the process-noise density q, and steps:
  {"predict": dt}  or  {"rows": [...], "z": [...], "R": [[...]], "accepted": bool, "d2": float}
each followed by ugvdata's x and P. Rejected updates (Mahalanobis gate) must be rejected by the
same distance computed here, and leave the filter unchanged.
"""
import json
import sys

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class Planar(ExtendedKalmanFilter):
    """Unicycle x, y, yaw, v, ω; constant velocity."""

    def predict_x(self, u=0):
        x, y, yaw, v, w = self.x[:, 0]
        dt = self.dt
        self.x = np.array([[x + v * np.cos(yaw) * dt], [y + v * np.sin(yaw) * dt], [wrap(yaw + w * dt)], [v], [w]])


def jacobian(x, dt):
    yaw, v = x[2, 0], x[3, 0]
    f = np.eye(5)
    f[0, 2] = -v * np.sin(yaw) * dt
    f[0, 3] = np.cos(yaw) * dt
    f[1, 2] = v * np.cos(yaw) * dt
    f[1, 3] = np.sin(yaw) * dt
    f[2, 4] = dt
    return f


def close(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.all(np.abs(a - b) <= 1e-9 * np.maximum(np.abs(a), np.abs(b)) + 1e-12)


def main():
    sc = json.load(open(sys.argv[1]))
    kf = Planar(dim_x=5, dim_z=1)
    kf.x = np.array(sc["x0"], float).reshape(5, 1)
    kf.P = np.array(sc["P0"], float)
    q = np.array(sc["q"], float)
    worst = 0.0
    for n, st in enumerate(sc["steps"]):
        if "predict" in st:
            dt = st["predict"]
            kf.F = jacobian(kf.x, dt)
            kf.Q = np.diag(q * dt)
            kf.dt = dt
            kf.predict()
        else:
            rows = st["rows"]
            H = np.zeros((len(rows), 5))
            for k, i in enumerate(rows):
                H[k, i] = 1.0
            R = np.array(st["R"], float)
            z = np.array(st["z"], float).reshape(-1, 1)

            def residual(a, b):
                y = a - b
                for k, i in enumerate(rows):
                    if i == 2:
                        y[k, 0] = wrap(y[k, 0])
                return y

            y = residual(z, H @ kf.x)
            S = H @ kf.P @ H.T + R
            d2 = float((y.T @ np.linalg.inv(S) @ y)[0, 0])
            if not close(d2, st["d2"]):
                raise SystemExit(f"step {n}: Mahalanobis d² {st['d2']} != {d2}")
            if st["accepted"]:
                kf.update(z, HJacobian=lambda x: H, Hx=lambda x: H @ x, R=R, residual=residual)
            elif d2 <= st["gate"] ** 2:
                raise SystemExit(f"step {n}: ugvdata rejected d² {d2} within the gate {st['gate']}")
        x, P = np.array(st["x"]), np.array(st["P"])
        if not (close(kf.x[:, 0], x) and close(kf.P, P)):
            raise SystemExit(f"step {n}: ugvdata x {x} P diag {np.diag(P)} != filterpy x {kf.x[:, 0]} P diag {np.diag(kf.P)}")
        worst = max(worst, float(np.max(np.abs(kf.x[:, 0] - x) / np.maximum(np.abs(x), 1e-300))))
    print(f"filterpy agrees on {len(sc['steps'])} steps; worst relative state difference {worst:.3g}")


if __name__ == "__main__":
    main()
