"""NDT-P2D (`ndt`): point-to-distribution Normal Distributions Transform, scan to scan, in NumPy.

Magnusson's formulation (PhD thesis, Orebro 2009, ch. 6): the previous sweep's points fall into
cubic voxels, each with enough points becomes a Gaussian (mean and covariance, the covariance's
small eigenvalues raised to a share of the largest so that flat voxels stay invertible). The score
of a source point at y is the mixture -d1 exp(-d2/2 q' C q), q = y - mean, C the inverse
covariance, with d1 and d2 from the voxel size and the outlier share (eq. 6.8). Newton steps on the
summed score use its analytic gradient and Hessian (eqs. 6.12-6.13), here for a rotation vector
and a translation applied on the left of the current pose, with a backtracking line search. Each
source point scores against the voxel it falls in and the six beside it (PCL's DIRECT7), which
widens the basin; coarser grids first (`voxels_m`) widen it more (Magnusson's multi-resolution
scheme): on 1-3 m voxels a highway's ring patterns hold a scan-to-scan search at the identity.
No library on the registries ships NDT for this Python, so it is written here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import small_gicp
from pydantic import Field, PositiveFloat

from ..geometry import apply_step, pack_cells, voxel_cells, voxel_keys
from .method import (
    NOMINAL_INTERVAL_S,
    InitialGuess,
    MethodOptions,
    OdometryMethod,
    RegistrationFailed,
    Runtime,
    SweepUnusable,
    initial_guess,
    register_method,
)
from .timing import StageTimer

# The voxel a point falls in and its six face neighbours.
_DIRECT7 = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


class NdtOptions(MethodOptions):
    voxels_m: tuple[PositiveFloat, ...] = Field(
        (6.0, 1.0),
        min_length=1,
        description="edges of the target's Gaussian voxels, coarse to fine: one alignment on each grid",
    )
    downsampling_m: float = Field(0.5, gt=0.0, description="voxel grid the source sweep is downsampled on")
    min_voxel_points: int = Field(6, ge=4, description="a voxel with fewer points gets no Gaussian")
    min_eigenvalue_share: float = Field(
        0.01, gt=0.0, le=1.0, description="a covariance's eigenvalues are raised to this share of its largest"
    )
    outlier_share: float = Field(0.55, ge=0.0, lt=1.0, description="share of the score's uniform outlier part")
    max_iterations: int = Field(35, ge=1, description="Newton steps on each grid")
    converged_m: float = Field(1e-3, gt=0.0, description="a step shorter than this (m, and rad) ends the search")
    init: InitialGuess = Field(
        "identity", description="initial guess: the identity (the paper's table) or the last motion"
    )
    min_points: int = Field(100, ge=1, description="fewer points, Gaussians or matched points: a failed registration")


@dataclass(frozen=True)
class NdtGrid:
    """The target's Gaussians, looked up by voxel key."""

    voxel_m: float
    keys: np.ndarray  # int64 [V], sorted
    means: np.ndarray  # [V, 3]
    roots: np.ndarray  # [V, 3, 3]: L with L L' the inverse covariance

    @classmethod
    def build(cls, points: np.ndarray, voxel_m: float, min_points: int, min_share: float) -> NdtGrid:
        xyz = np.asarray(points[:, :3], dtype=np.float64)
        keys, inverse, counts = np.unique(voxel_keys(xyz, voxel_m), return_inverse=True, return_counts=True)
        keep = counts >= min_points
        n = counts[keep].astype(np.float64)

        def summed(values: np.ndarray) -> np.ndarray:
            return np.bincount(inverse, weights=values, minlength=len(keys))[keep]

        means = np.stack([summed(xyz[:, i]) for i in range(3)], axis=1) / n[:, None]
        covariances = np.empty((len(n), 3, 3))
        for i in range(3):
            for j in range(i, 3):
                moment = summed(xyz[:, i] * xyz[:, j])
                covariances[:, i, j] = covariances[:, j, i] = (moment - n * means[:, i] * means[:, j]) / (n - 1)
        values, vectors = np.linalg.eigh(covariances)
        values = np.maximum(values, np.maximum(values[:, -1:] * min_share, 1e-6))
        roots = vectors / np.sqrt(values)[:, None, :]  # C = roots roots'
        return cls(voxel_m, keys[keep], means, roots)

    def __len__(self) -> int:
        return len(self.keys)

    def pairs(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point index, Gaussian index) of every point with a Gaussian in its voxel or beside it."""
        candidates = pack_cells(voxel_cells(xyz, self.voxel_m)[:, None, :] + _DIRECT7[None, :, :]).reshape(-1)
        slots = np.clip(np.searchsorted(self.keys, candidates), 0, len(self.keys) - 1)
        found = self.keys[slots] == candidates
        points = np.repeat(np.arange(len(xyz)), len(_DIRECT7))
        return points[found], slots[found]


def score_constants(voxel_m: float, outlier_share: float) -> tuple[float, float]:
    """(d1, d2) of Magnusson's eq. 6.8: the Gaussian-plus-uniform mixture's log fitted by a Gaussian."""
    c1 = 10.0 * (1.0 - outlier_share)
    c2 = outlier_share / voxel_m**3
    d3 = -np.log(c2) if c2 > 0 else 0.0
    d1 = -np.log(c1 + c2) - d3
    d2 = -2.0 * np.log((-np.log(c1 * np.exp(-0.5) + c2) - d3) / d1)
    return float(d1), float(d2)


class NdtAligner:
    """Newton's method on the NDT score of a source cloud against one grid."""

    def __init__(self, grid: NdtGrid, outlier_share: float):
        self.grid = grid
        d1, self.d2 = score_constants(grid.voxel_m, outlier_share)
        self.weight = -d1  # > 0: each term of the score to maximise is weight * exp(-d2/2 m)

    def _terms(self, source: np.ndarray, pose: np.ndarray):
        y = source @ pose[:3, :3].T + pose[:3, 3]
        points, gaussians = self.grid.pairs(y)
        y = y[points]
        L = self.grid.roots[gaussians]
        Lq = np.einsum("pki,pk->pi", L, y - self.grid.means[gaussians])  # L' q
        e = self.weight * np.exp(-0.5 * self.d2 * np.einsum("pi,pi->p", Lq, Lq))
        return points, y, L, Lq, e

    def cost(self, source: np.ndarray, pose: np.ndarray) -> float:
        return -float(self._terms(source, pose)[4].sum())

    def newton_step(self, source: np.ndarray, pose: np.ndarray):
        """(cost, gradient, Hessian, points matched) of the negated score at `pose`.

        With q' C J = [a', (y x a)'] (a = C q) and J' C J = G' G (G = L' J, rows [l', (y x l)'] for
        each column l of L), every sum over points is one matrix product."""
        points, y, L, Lq, e = self._terms(source, pose)
        matched = len(np.unique(points))
        d2 = self.d2
        a = np.einsum("pij,pj->pi", L, Lq)
        ja = np.concatenate([a, np.cross(y, a)], axis=1)
        columns = np.swapaxes(L, 1, 2)  # [P, 3 columns, 3]
        G = np.concatenate([columns, np.cross(y[:, None, :], columns)], axis=2).reshape(-1, 6)
        s = e * d2
        Gs = G * np.repeat(np.sqrt(s), 3)[:, None]
        hessian = Gs.T @ Gs - d2 * (ja * s[:, None]).T @ ja
        ay = (a * s[:, None]).T @ y  # sum of s a y'
        hessian[3:, 3:] += 0.5 * (ay + ay.T) - np.trace(ay) * np.eye(3)
        gradient = s @ ja
        return -float(e.sum()), gradient, hessian, matched

    def align(self, source: np.ndarray, guess: np.ndarray, iterations: int, converged: float):
        """(pose, points matched) after at most `iterations` Newton steps from `guess`."""
        pose = guess.copy()
        matched = 0
        for _ in range(iterations):
            cost, gradient, hessian, matched = self.newton_step(source, pose)
            if matched == 0:
                break
            step = _descent(hessian, gradient)
            size = 1.0
            for _ in range(8):  # backtrack until the score improves
                trial = apply_step(pose, size * step)
                if self.cost(source, trial) < cost:
                    break
                size *= 0.5
            else:
                break
            pose = trial
            if np.linalg.norm(size * step) < converged:
                break
        return pose, matched


def _descent(hessian: np.ndarray, gradient: np.ndarray) -> np.ndarray:
    """The Newton step, the Hessian's eigenvalues raised where they are not positive."""
    values, vectors = np.linalg.eigh(0.5 * (hessian + hessian.T))
    floor = max(1e-6 * np.abs(values).max(), 1e-12)
    values = np.where(values > floor, values, np.abs(values) + floor)
    return -(vectors @ ((vectors.T @ gradient) / values))


@register_method("ndt", NdtOptions, "point-to-distribution NDT, scan to scan (Magnusson)")
class NdtMethod(OdometryMethod):
    name = "ndt"

    def __init__(self, options: NdtOptions | None = None, runtime: Runtime | None = None):
        super().__init__(options or NdtOptions(), runtime)
        self.reset()

    def settings(self) -> dict:
        return {"library": "selfvoxelo (NumPy)", "neighbourhood": "DIRECT7"}

    def reset(self) -> None:
        self._grids: list[NdtGrid] | None = None

    def _grids_of(self, points: np.ndarray) -> list[NdtGrid]:
        o = self.options
        return [NdtGrid.build(points, size, o.min_voxel_points, o.min_eigenvalue_share) for size in o.voxels_m]

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        o = self.options
        with timer.stage("voxelize"):
            source = np.asarray(
                small_gicp.voxelgrid_sampling(points[:, :3].astype(np.float64), o.downsampling_m).points()
            )[:, :3]
        if len(source) < o.min_points:
            raise SweepUnusable(
                f"only {len(source)} points after {o.downsampling_m} m downsampling (need {o.min_points})"
            )
        with timer.stage("features"):
            grids = self._grids_of(points)
        if len(grids[-1]) < o.min_points:
            raise SweepUnusable(f"only {len(grids[-1])} voxels of {o.voxels_m[-1]} m with {o.min_voxel_points} points")
        targets, self._grids = self._grids, grids
        if targets is None:
            return None
        pose = initial_guess(o.init, prior)
        with timer.stage("registration"):
            for grid in targets:
                pose, matched = NdtAligner(grid, o.outlier_share).align(source, pose, o.max_iterations, o.converged_m)
        if matched < o.min_points or not np.all(np.isfinite(pose)):
            raise RegistrationFailed(f"ndt: only {matched} points near a Gaussian of the previous sweep")
        return pose
