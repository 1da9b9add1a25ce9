"""The One Euro filter (Casiez, Roussel and Vogel, CHI 2012) for poses.

A low-pass filter whose cut-off rises with speed: slow motion is smoothed hard (little
jitter), fast motion barely (little lag). Used on continuous input only; keyframes are
taken as they are. Rotations are filtered as quaternions (w, x, y, z), sign-aligned with
the previous output and renormalised; translations in metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _alpha(cutoff: FloatArray | float, dt: float) -> FloatArray:
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff, float))
    return np.asarray(1.0 / (1.0 + tau / dt))


class OneEuroFilter:
    """One Euro filter over a vector signal.

    Parameters
    ----------
    min_cutoff : float, Hz
        Cut-off at rest (lower = smoother when still).
    beta : float, s per unit
        How fast the cut-off rises with speed (higher = less lag when moving).
    derivative_cutoff : float, Hz
        Cut-off of the speed estimate.
    """

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.5, derivative_cutoff: float = 1.0):
        self.min_cutoff = min_cutoff
        self.beta = beta
        self.derivative_cutoff = derivative_cutoff
        self._value: FloatArray | None = None
        self._speed: FloatArray | None = None

    def reset(self) -> None:
        """Forget the history (the next sample passes through unchanged)."""
        self._value = None
        self._speed = None

    def __call__(self, value: FloatArray, dt: float) -> FloatArray:
        """Filter one sample.

        Parameters
        ----------
        value : ndarray, shape (n,)
        dt : float, seconds since the previous sample (> 0)

        Returns
        -------
        ndarray, shape (n,)
        """
        value = np.asarray(value, dtype=np.float64)
        if self._value is None or self._speed is None or dt <= 0:
            self._value = value.copy()
            self._speed = np.zeros_like(value)
            return value.copy()
        speed = (value - self._value) / dt
        a_d = _alpha(self.derivative_cutoff, dt)
        self._speed = a_d * speed + (1 - a_d) * self._speed
        cutoff = self.min_cutoff + self.beta * float(np.linalg.norm(self._speed))
        a = _alpha(cutoff, dt)
        self._value = a * value + (1 - a) * self._value
        return self._value.copy()


class PoseFilter:
    """One Euro filtering of a rigid pose: quaternion and translation filtered separately.

    Parameters
    ----------
    rotation : OneEuroFilter, optional
        For the quaternion (speed in quaternion units per second).
    translation : OneEuroFilter, optional
        For the translation (speed in metres per second).
    """

    def __init__(
        self, rotation: OneEuroFilter | None = None, translation: OneEuroFilter | None = None
    ) -> None:
        self.rotation = rotation or OneEuroFilter(min_cutoff=1.5, beta=0.8)
        self.translation = translation or OneEuroFilter(min_cutoff=1.5, beta=20.0)
        self._last_q: FloatArray | None = None

    def reset(self) -> None:
        """Forget the history."""
        self.rotation.reset()
        self.translation.reset()
        self._last_q = None

    def __call__(self, transform: FloatArray, dt: float) -> FloatArray:
        """Filter a 4x4 rigid transform, returns the smoothed one."""
        from puppetcap.skeleton.rotations import matrix_from_quaternion, quaternion_from_matrix

        q = quaternion_from_matrix(transform[:3, :3])
        if self._last_q is not None and float(q @ self._last_q) < 0:
            q = -q
        q_f = self.rotation(q, dt)
        q_f /= np.linalg.norm(q_f)
        self._last_q = q_f
        out = np.eye(4)
        out[:3, :3] = matrix_from_quaternion(q_f)
        out[:3, 3] = self.translation(transform[:3, 3], dt)
        return out


class PoseFilterBank:
    """One Euro filters for many rigid poses at once (one slot per marker), vectorised.

    Each slot behaves as a :class:`PoseFilter` with the same settings: quaternion and
    translation filtered separately, the quaternion sign-aligned with the slot's previous
    output; a slot's first sample (or the first after :meth:`reset`) passes unchanged.

    Parameters
    ----------
    n_slots : int
    rotation_cutoff, rotation_beta : float
        Minimum cut-off (Hz) and speed coefficient for the quaternion.
    translation_cutoff, translation_beta : float
        The same for the translation (speed in metres per second).
    derivative_cutoff : float, Hz
    """

    def __init__(
        self,
        n_slots: int,
        *,
        rotation_cutoff: float = 1.5,
        rotation_beta: float = 0.8,
        translation_cutoff: float = 1.5,
        translation_beta: float = 20.0,
        derivative_cutoff: float = 1.0,
    ) -> None:
        self._cutoff = np.array([rotation_cutoff, translation_cutoff])
        self._beta = np.array([rotation_beta, translation_beta])
        self.derivative_cutoff = derivative_cutoff
        self._q = np.zeros((n_slots, 4))
        self._q_speed = np.zeros((n_slots, 4))
        self._t = np.zeros((n_slots, 3))
        self._t_speed = np.zeros((n_slots, 3))
        self._started = np.zeros(n_slots, dtype=bool)

    def reset(self, slots: NDArray[np.intp] | None = None) -> None:
        """Forget the history of ``slots`` (all when None)."""
        if slots is None:
            self._started[:] = False
        else:
            self._started[slots] = False

    def __call__(self, slots: NDArray[np.intp], transforms: FloatArray, dt: float) -> FloatArray:
        """Filter one sample per slot.

        Parameters
        ----------
        slots : ndarray, shape (m,), int
            Distinct slot indices.
        transforms : ndarray, shape (m, 4, 4), metres
            Rigid transforms, one per slot.
        dt : float, seconds since the previous sample (> 0)

        Returns
        -------
        ndarray, shape (m, 4, 4)
            The smoothed transforms.
        """
        from puppetcap.skeleton.rotations import matrix_from_quaternion, quaternion_from_matrix

        slots = np.asarray(slots, dtype=np.intp)
        q = quaternion_from_matrix(transforms[:, :3, :3])
        t = np.asarray(transforms[:, :3, 3], dtype=np.float64)
        started = self._started[slots] & (dt > 0)
        q = np.where(((q * self._q[slots]).sum(axis=1) < 0)[:, None] & started[:, None], -q, q)
        q_speed = (q - self._q[slots]) / max(dt, 1e-9)
        t_speed = (t - self._t[slots]) / max(dt, 1e-9)
        a_d = _alpha(self.derivative_cutoff, max(dt, 1e-9))
        q_speed = a_d * q_speed + (1 - a_d) * self._q_speed[slots]
        t_speed = a_d * t_speed + (1 - a_d) * self._t_speed[slots]
        speeds = np.stack([np.linalg.norm(q_speed, axis=1), np.linalg.norm(t_speed, axis=1)], 1)
        a = _alpha(self._cutoff + self._beta * speeds, max(dt, 1e-9))
        q_out = a[:, :1] * q + (1 - a[:, :1]) * self._q[slots]
        t_out = a[:, 1:] * t + (1 - a[:, 1:]) * self._t[slots]
        q_out = np.where(started[:, None], q_out, q)
        t_out = np.where(started[:, None], t_out, t)
        q_out /= np.linalg.norm(q_out, axis=1, keepdims=True)
        self._q[slots], self._t[slots] = q_out, t_out
        self._q_speed[slots] = np.where(started[:, None], q_speed, 0.0)
        self._t_speed[slots] = np.where(started[:, None], t_speed, 0.0)
        self._started[slots] = True
        out = np.zeros((len(slots), 4, 4))
        out[:, :3, :3] = matrix_from_quaternion(q_out)
        out[:, :3, 3] = t_out
        out[:, 3, 3] = 1.0
        return out
