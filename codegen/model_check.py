"""Is the nominal model fit for a model-assisted law? f_nom sampled over the declared ranges.

A model-assisted law evaluates f_nom(y, v) every sample (codegen.controller), on the board in
float32, at any position and velocity inside the spec's declared ranges. A model that is not
finite there (log(theta) at theta <= 0, sin(theta)/theta at 0), has a pole inside them
(1/cos(theta) at pi/2) or jumps (sign(v)) puts NaN, huge or chattering torques into the law.
`check_nominal_drift` refuses such a model, naming the offending point:

1. f_nom and its gradient are evaluated on a grid of GRID x GRID points spanning the position
   and velocity ranges (ends and 0 included); each must be finite, and f_nom must lie inside the
   declared eta range (eta = f + d includes f itself, so a value outside it is a pole or a
   range the spec itself contradicts).
2. Near the steepest samples, |f_nom| is maximised along each axis between the neighbouring
   grid points (golden section), so a pole between two grid points is found and refused by 1.
3. Between neighbouring grid points whose difference is far larger than the gradients at both
   ends allow, the interval is bisected: a steep smooth function (tanh(v / 0.01)) resolves, a
   jump does not and is refused as not continuous.

Sampling is not a proof: a feature narrower than the grid and away from steep samples can pass
(the fixed-point back end's interval analysis, codegen.fixed.ranges, is the sound check). This
is the cheap one every back end and the Python simulation get.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from kappa.codegen.errors import SpecError
from kappa.codegen.spec import PlantSpec

#: grid points per axis (257 x 257 evaluations: tens of milliseconds)
GRID = 257
#: steepest samples refined per axis (step 2)
REFINED = 16
#: a neighbouring difference above JUMP_FACTOR x spacing x the larger end gradient is bisected
JUMP_FACTOR = 4.0
#: bisection steps (a factor 2^-60 of the grid spacing: below float64 resolution)
BISECTIONS = 60
#: intervals bisected per axis, the worst first
BISECTED = 32

_PASSED: set[str] = set()  # hashes of specs already checked (the check depends only on the spec)


class _Model:
    """f_nom and its gradient as one vectorised evaluation."""

    def __init__(self, spec: PlantSpec) -> None:
        x, v = ca.SX.sym("x"), ca.SX.sym("v")
        f = spec.nominal_drift(x, v)
        self.fn = ca.Function("f_nom_check", [x, v], [f, ca.jacobian(f, x), ca.jacobian(f, v)])

    def __call__(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, v = np.broadcast_arrays(np.asarray(x, float).ravel(), np.asarray(v, float).ravel())
        with np.errstate(all="ignore"):
            out = self.fn.map(x.size)(x[None, :], v[None, :])
        return tuple(np.asarray(o, float).ravel() for o in out)


def check_nominal_drift(spec: PlantSpec) -> None:
    """Raise SpecError naming a point of the declared ranges where f_nom is unfit (module doc)."""
    if spec.hash in _PASSED:
        return
    _Checker(spec).run()
    _PASSED.add(spec.hash)


class _Checker:
    def __init__(self, spec: PlantSpec) -> None:
        self.spec = spec
        self.model = _Model(spec)
        self.eta = spec.ranges["eta"]
        self.axes = [self._axis(spec.ranges["position"]), self._axis(spec.ranges["velocity"])]
        self.names = [spec.position.name(), spec.velocity.name()]
        self.units = [spec.units["position"], spec.units["velocity"]]

    @staticmethod
    def _axis(rng) -> np.ndarray:
        grid = np.linspace(rng.min, rng.max, GRID)
        return np.union1d(grid, [0.0]) if rng.min < 0.0 < rng.max else grid

    def run(self) -> None:
        xs, vs = np.meshgrid(*self.axes, indexing="ij")
        f, gx, gv = self.model(xs, vs)
        self._check_points(xs.ravel(), vs.ravel(), f, gx, gv)
        shape = xs.shape
        f, grads = f.reshape(shape), (gx.reshape(shape), gv.reshape(shape))
        for axis in (0, 1):
            self._refine_steep(axis, xs, vs, grads[axis])
            self._check_jumps(axis, xs, vs, f, grads[axis])

    # ----------------------------------------------------------------- the checks
    def _where(self, x: float, v: float) -> str:
        return f"{self.names[0]} = {x:.6g} {self.units[0]}, {self.names[1]} = {v:.6g} {self.units[1]}"

    def _refuse(self, what: str) -> None:
        raise SpecError(f"{self.spec.label}: a model-assisted law needs f_nom finite and smooth over the"
                        f" declared position and velocity ranges, but {what}")

    def _check_points(self, x, v, f, gx, gv) -> None:
        for values, what in ((f, "f_nom"), (gx, f"d f_nom / d {self.names[0]}"),
                             (gv, f"d f_nom / d {self.names[1]}")):
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                i = bad[0]
                self._refuse(f"{what} = {values[i]:g} at {self._where(x[i], v[i])}")
        outside = np.flatnonzero((f < self.eta.min) | (f > self.eta.max))
        if outside.size:
            i = outside[np.argmax(np.abs(f[outside]))]
            self._refuse(f"f_nom = {f[i]:.6g} at {self._where(x[i], v[i])} is outside the declared eta range"
                         f" [{self.eta.min:g}, {self.eta.max:g}] {self.eta.unit} (eta = f + d contains f): a pole"
                         " of the model, or an eta range too narrow")

    def _line(self, axis: int, x: np.ndarray, v: np.ndarray, t: np.ndarray):
        """Points moved along `axis` to coordinates t (the other coordinate kept)."""
        return (t, v) if axis == 0 else (x, t)

    def _refine_steep(self, axis: int, xs, vs, grad) -> None:
        """Golden-section maximisation of |f_nom| along `axis` around the steepest samples."""
        grid = self.axes[axis]
        flat = np.argsort(-np.abs(grad), axis=None)[:REFINED]
        idx = np.array(np.unravel_index(flat, grad.shape))
        k = idx[axis]
        lo = grid[np.maximum(k - 1, 0)]
        hi = grid[np.minimum(k + 1, grid.size - 1)]
        x, v = xs.ravel()[flat], vs.ravel()[flat]
        ratio = (math.sqrt(5.0) - 1.0) / 2.0
        a, b = lo.copy(), hi.copy()
        for _ in range(BISECTIONS):
            c, d = b - ratio * (b - a), a + ratio * (b - a)
            fc, fd = (self._magnitude(*self._line(axis, x, v, t)) for t in (c, d))
            left = fc >= fd
            b = np.where(left, d, b)
            a = np.where(left, a, c)
        t = (a + b) / 2.0
        self._check_points(*self._line(axis, x, v, t), *self.model(*self._line(axis, x, v, t)))

    def _magnitude(self, x, v) -> np.ndarray:
        f = self.model(x, v)[0]
        return np.where(np.isfinite(f), np.abs(f), np.inf)

    def _check_jumps(self, axis: int, xs, vs, f, grad) -> None:
        """Bisect intervals whose difference the end gradients cannot explain; refuse a jump."""
        df = np.abs(np.diff(f, axis=axis))
        h = np.diff(self.axes[axis])
        h = h[:, None] if axis == 0 else h[None, :]
        g = np.abs(grad)
        g = np.maximum(g[:-1, :], g[1:, :]) if axis == 0 else np.maximum(g[:, :-1], g[:, 1:])
        tol = 1e-9 * (self.eta.max - self.eta.min)
        excess = df - (JUMP_FACTOR * h * g + tol)
        flat = np.argsort(-excess, axis=None)[:BISECTED]
        flat = flat[excess.ravel()[flat] > 0]
        if not flat.size:
            return
        idx = np.array(np.unravel_index(flat, excess.shape))
        a = self.axes[axis][idx[axis]]
        b = self.axes[axis][idx[axis] + 1]
        other = self.axes[1 - axis][idx[1 - axis]]
        x = v = other
        for _ in range(BISECTIONS):
            m = (a + b) / 2.0
            (fa, ga), (fm, gm), (fb, gb) = ((r[0], r[1 + axis]) for r in
                                            (self.model(*self._line(axis, x, v, t)) for t in (a, m, b)))
            left = np.abs(fm - fa) - JUMP_FACTOR * (m - a) * np.maximum(np.abs(ga), np.abs(gm))
            right = np.abs(fb - fm) - JUMP_FACTOR * (b - m) * np.maximum(np.abs(gm), np.abs(gb))
            go_left = ~(right > left)  # NaN goes left: the ends are checked below
            a, b = np.where(go_left, a, m), np.where(go_left, m, b)
        ends = [self._line(axis, x, v, t) for t in (a, b)]
        values = [self.model(*e) for e in ends]
        for e, r in zip(ends, values):
            self._check_points(*e, *r)
        jump = np.abs(values[1][0] - values[0][0])
        worst = int(np.argmax(jump))
        if jump[worst] > 1e3 * tol:
            t = (a[worst] + b[worst]) / 2.0
            point = (t, other[worst]) if axis == 0 else (other[worst], t)
            self._refuse(f"f_nom jumps by {jump[worst]:.6g} {self.eta.unit} at {self._where(*point)}"
                         " (not continuous; smooth it, e.g. sign(v) as tanh(v / v_s))")
