"""Levenberg–Marquardt over the whole segment with a block-banded normal-equation solve.

Per-frame residuals give a block-diagonal JᵀJ; smoothness (velocity and acceleration of the
tangent-space trajectory) couples each frame to its two neighbours on either side (the same
dof only), and the
centre-of-pressure rows of frame t (a second difference of the CoM) couple all dofs of
frames t−1..t+1. So the system has lower bandwidth 3·nv − 1, and ``solveh_banded`` factors
it in O(T·nv·(3nv)²), instead of O((T·nv)³) for the dense (T·nv)² matrix.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ams.synth.problem import Problem, difference, integrate


@dataclass
class SolveStats:
    iterations: int = 0
    cost: float = float("inf")
    linear_s: float = 0.0  # time in the linear solves
    history: list[float] = field(default_factory=list)


class BandedLM:
    """LM for one ``Problem``; band index arrays are built once per problem shape."""

    def __init__(self, problem: Problem, dense: bool = False):
        self.problem = problem
        self.dense = dense
        frames, nv = problem.frames, problem.nv
        self.frames, self.nv = frames, nv
        li, lj = np.tril_indices(nv)
        self._li, self._lj = li, lj
        starts = np.arange(frames) * nv
        self._diag_rows = np.broadcast_to(li - lj, (frames, li.size))
        self._diag_cols = starts[:, None] + lj[None, :]
        cfg = problem.cfg
        d1 = np.diff(np.eye(frames), axis=0)  # (T−1, T)
        # Second differences with the segment at rest before its first frame and after its
        # last (the clip holds its last frame): the motion must start and stop smoothly.
        eye = np.eye(frames)
        d2 = np.diff(np.vstack([eye[:1], eye, eye[-1:]]), n=2, axis=0)  # (T, T)
        self._d1, self._d2 = d1, d2
        self._w_vel, self._w_acc = cfg.w_vel, cfg.w_acc
        smooth = cfg.w_vel * d1.T @ d1 + cfg.w_acc * d2.T @ d2  # (T, T) pentadiagonal
        self._smooth = smooth
        self._smooth_band = np.zeros((3 * nv, frames * nv))
        for k in range(3):
            values = np.diagonal(smooth, -k)  # smooth[t+k, t]
            for dof in range(nv):
                self._smooth_band[k * nv, np.arange(frames - k) * nv + dof] = values
        self._coupled = self._coupled_indices()

    def _coupled_indices(self) -> list[tuple[int, int, np.ndarray, tuple[np.ndarray, ...]]]:
        """For each pair of neighbour offsets (a ≥ b) of a coupled residual at frame t: the
        frames t where both exist and the band positions of block (t+a, t+b)."""
        frames, nv = self.frames, self.nv
        out: list[tuple[int, int, np.ndarray, tuple[np.ndarray, ...]]] = []
        i, j = np.meshgrid(np.arange(nv), np.arange(nv), indexing="ij")
        for a in (-1, 0, 1):
            for b in (-1, 0, 1):
                if a < b:
                    continue
                t = np.arange(max(0, -b, -a), min(frames, frames - a, frames - b))
                keep = (i >= j) if a == b else np.ones_like(i, dtype=bool)
                rows = (t[:, None] + a) * nv + i[keep][None, :]
                cols = (t[:, None] + b) * nv + j[keep][None, :]
                out.append((a, b, t, (rows - cols, cols, i[keep], j[keep])))
        return out

    def _smooth_terms(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        v = difference(q, self.problem.joint_qpos)
        a = np.concatenate([v[:1], np.diff(v, axis=0), -v[-1:]])  # rest-padded, as _d2
        cost = self._w_vel * float(np.sum(v * v)) + self._w_acc * float(np.sum(a * a))
        grad = self._w_vel * self._d1.T @ v + self._w_acc * self._d2.T @ a
        return cost, grad

    def cost(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        r = self.problem.forward(q)
        coupled = self.problem.cop_residuals()
        smooth_cost, _ = self._smooth_terms(q)
        return float(np.sum(r * r)) + float(np.sum(coupled * coupled)) + smooth_cost, r

    def normal_equations(self, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Banded (lower) JᵀJ and the gradient Jᵀr, at the last forward pass."""
        jac = self.problem.jacobian()
        jac_t = jac.transpose(0, 2, 1)
        blocks = jac_t @ jac  # batched BLAS; einsum is several times slower here
        grad = (jac_t @ r[:, :, None])[:, :, 0] + self._smooth_terms(q)[1]
        band = self._smooth_band.copy()
        band[self._diag_rows, self._diag_cols] += blocks[:, self._li, self._lj]
        self._add_coupled(band, grad)
        return band, grad.reshape(-1)

    def _add_coupled(self, band: np.ndarray, grad: np.ndarray) -> None:
        """Gauss–Newton terms of the residuals that span frames t−1..t+1 (the CoP rows)."""
        r = self.problem.cop_residuals()
        if not r.any():
            return
        jac = self.problem.cop_jacobian()  # (T, 3, k, nv), offsets −1, 0, +1
        frames = self.frames
        jac_t = jac.transpose(0, 1, 3, 2)  # (T, 3, nv, k)
        for offset in (-1, 0, 1):
            t = np.arange(max(0, -offset), min(frames, frames - offset))
            grad[t + offset] += (jac_t[t, offset + 1] @ r[t, :, None])[:, :, 0]
        for a, b, t, (band_rows, band_cols, i, j) in self._coupled:
            block = jac_t[t, a + 1] @ jac[t, b + 1]  # batched BLAS, as normal_equations
            band[band_rows, band_cols] += block[:, i, j]

    def solve_step(self, band: np.ndarray, grad: np.ndarray) -> np.ndarray:
        if self.dense:
            return -scipy.linalg.cho_solve(scipy.linalg.cho_factor(band_to_dense(band)), grad)
        return -scipy.linalg.solveh_banded(band, grad, lower=True, check_finite=False)

    def run(self, q: np.ndarray, iterations: int, tol: float) -> tuple[np.ndarray, SolveStats]:
        stats = SolveStats()
        damping = 1e-3
        cost, r = self.cost(q)
        stats.history.append(cost)
        fresh = True
        for _ in range(iterations):
            stats.iterations += 1
            if fresh:
                band_base, grad = self.normal_equations(q, r)
                diag = band_base[0].copy()
            band = band_base.copy()
            band[0] = diag + damping * (diag + 1e-3)
            start = time.perf_counter()
            try:
                step = self.solve_step(band, grad)
            except (np.linalg.LinAlgError, ValueError):
                damping *= 10.0
                fresh = False
                continue
            finally:
                stats.linear_s += time.perf_counter() - start
            trial = integrate(q, step.reshape(self.frames, self.nv), self.problem.joint_qpos)
            new_cost, new_r = self.cost(trial)
            if np.isfinite(new_cost) and new_cost < cost:
                decrease = (cost - new_cost) / max(cost, 1e-12)
                q, r, cost = trial, new_r, new_cost
                damping = max(damping * 0.3, 1e-7)
                fresh = True
                stats.history.append(cost)
                if decrease < tol:
                    break
            else:
                damping *= 10.0
                fresh = False  # the Jacobian at q is still valid; only the damping changes
                if damping > 1e8:
                    break
        stats.cost = cost
        return q, stats


def band_to_dense(band: np.ndarray) -> np.ndarray:
    """The symmetric matrix of a lower band (for the dense baseline)."""
    bands, n = band.shape
    dense = np.zeros((n, n))
    for k in range(bands):
        idx = np.arange(n - k)
        dense[idx + k, idx] = band[k, : n - k]
        dense[idx, idx + k] = band[k, : n - k]
    return dense
