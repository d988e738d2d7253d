"""Constant-velocity Kalman filter for the landing target's position.

State: position p (3, metres) and velocity v (3, m/s) in one fixed frame chosen by the caller (the
flight loop uses local NED axes). Process noise is white acceleration of spectral density
``accel_sigma**2`` (the standard discrete "constant velocity" model: Bar-Shalom, *Estimation with
Applications to Tracking*, 6.2.2). Times are seconds on one clock (the loop's capture clock).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .options import option

# 99.9 % quantile of the chi-square distribution with 3 degrees of freedom: innovations beyond it are
# "a jump larger than the filter allows".
CHI2_3DOF_999 = 16.266


@dataclass
class FilterOptions:
    accel_sigma: float = option(2.0, "Kalman filter white acceleration 1-sigma, m/s^2 (a copter's manoeuvres while landing)",
                                min=1e-3)
    init_vel_sigma: float = option(1.0, "a new track's velocity 1-sigma, m/s (the pad is nearly still in NED: a landing's "
                                        "descent)", min=1e-3)
    meas_sigma_floor: float = option(0.02, "lower bound on a measurement's 1-sigma per axis, m (model error)", min=0)
    gate_chi2: float = option(CHI2_3DOF_999, f"innovation Mahalanobis^2 above this is a jump ({CHI2_3DOF_999:g}: 99.9 % "
                                             "for 3 dof)", min=0.1)
    max_gap_s: float = option(1.0, "no accepted measurement for this long drops the track, s", min=0.01)
    reset_after: int = option(5, "this many rejected measurements in a row drop the track", min=1)
    confirm: int = option(2, "measurements a new track needs before anything is sent", min=1, max=100)
    pad_moves: bool = option(False, "the pad moves (a ship's deck): the target at the send time is the track's own "
                                    "prediction; otherwise the vehicle's displacement since capture (its LOCAL_POSITION_NED) "
                                    "moves the capture-time estimate there")


class ConstantVelocityKF:
    """One target track. ``update`` returns whether the measurement was accepted."""

    def __init__(self, options: FilterOptions | None = None):
        self.opt = options or FilterOptions()
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(6)
        self.P = np.eye(6)
        self.t: float | None = None
        self.n_updates = 0
        self.n_rejected_in_row = 0
        self.last_nis = 0.0

    @property
    def initialised(self) -> bool:
        return self.t is not None

    @property
    def confirmed(self) -> bool:
        return self.initialised and self.n_updates >= self.opt.confirm

    @staticmethod
    def _F(dt: float) -> np.ndarray:
        F = np.eye(6)
        F[0:3, 3:6] = dt * np.eye(3)
        return F

    def _Q(self, dt: float) -> np.ndarray:
        q = self.opt.accel_sigma ** 2
        Q = np.zeros((6, 6))
        Q[0:3, 0:3] = (dt ** 3 / 3.0) * q * np.eye(3)
        Q[0:3, 3:6] = (dt ** 2 / 2.0) * q * np.eye(3)
        Q[3:6, 0:3] = Q[0:3, 3:6]
        Q[3:6, 3:6] = dt * q * np.eye(3)
        return Q

    def predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, position covariance) predicted to time t, without changing the filter."""
        if self.t is None:
            raise ValueError("filter not initialised")
        dt = t - self.t
        F = self._F(dt)
        x = F @ self.x
        P = F @ self.P @ F.T + self._Q(abs(dt))
        return x[0:3].copy(), P[0:3, 0:3].copy()

    def _meas_cov(self, R: np.ndarray | None) -> np.ndarray:
        floor = self.opt.meas_sigma_floor ** 2 * np.eye(3)
        if R is None:
            return floor
        R = np.asarray(R, dtype=float).reshape(3, 3)
        R = 0.5 * (R + R.T)
        return R + floor

    def innovation_nis(self, t: float, z: np.ndarray, R: np.ndarray | None = None) -> float:
        """Normalised innovation squared of a measurement at t (inf when the filter is empty)."""
        if self.t is None:
            return float("inf")
        p, Pp = self.predicted(t)
        S = Pp + self._meas_cov(R)
        d = np.asarray(z, dtype=float) - p
        return float(d @ np.linalg.solve(S, d))

    def stale(self, t: float) -> bool:
        return self.t is not None and (t - self.t) > self.opt.max_gap_s

    def update(self, t: float, z, R=None) -> bool:
        """Fuses position z (3,) measured at time t with covariance R (3x3, m^2).

        Drops the track first when it is stale. A measurement whose innovation exceeds
        ``gate_chi2`` is rejected (returns False); after ``reset_after`` rejections in a row the
        track is dropped so that a wrong start cannot lock the filter out forever.
        """
        z = np.asarray(z, dtype=float).reshape(3)
        if not np.all(np.isfinite(z)):
            raise ValueError("measurement is not finite")
        Rm = self._meas_cov(R)
        if self.t is not None and self.stale(t):
            self.reset()
        if self.t is None:
            self.x = np.concatenate([z, np.zeros(3)])
            self.P = np.zeros((6, 6))
            self.P[0:3, 0:3] = Rm
            self.P[3:6, 3:6] = self.opt.init_vel_sigma ** 2 * np.eye(3)
            self.t = float(t)
            self.n_updates = 1
            self.n_rejected_in_row = 0
            self.last_nis = 0.0
            return True
        dt = t - self.t
        F = self._F(dt)
        x = F @ self.x
        P = F @ self.P @ F.T + self._Q(abs(dt))
        S = P[0:3, 0:3] + Rm
        d = z - x[0:3]
        nis = float(d @ np.linalg.solve(S, d))
        self.last_nis = nis
        if nis > self.opt.gate_chi2:
            self.n_rejected_in_row += 1
            if self.n_rejected_in_row >= self.opt.reset_after:
                self.reset()
            return False
        H = np.zeros((3, 6))
        H[:, 0:3] = np.eye(3)
        K = P @ H.T @ np.linalg.inv(S)
        self.x = x + K @ d
        self.P = (np.eye(6) - K @ H) @ P
        self.P = 0.5 * (self.P + self.P.T)
        self.t = float(t)
        self.n_updates += 1
        self.n_rejected_in_row = 0
        return True
