"""Seed 000 §III-C2 (eq. 2) on the MoBL-ARMS finger: move MyoHand's own path sites to match fitted moment arms.

The same objective, bounds and solver as :mod:`exo_gym.fidelity.optimize` (both build on
:mod:`exo_gym.fidelity.eq2` and its :func:`~exo_gym.fidelity.eq2.optimize_muscle`); what differs is the path: for one muscle, X holds the
(dx, dz) offsets [mm at the subject's size, body frame: x along the bone, z dorsal] of the sites
``MoblHand.path_sites`` lists (its via points on the phalanges, the last one before the MCP, and its side
sites). MoBL's wrapping surfaces are shared between muscles (the MCP's ellipsoid carries FDP, EDC, EIP and RI),
so they stay where MoBL put them; a side site picks the side a path passes a surface on, which is how a path
that jumps across its surface (RI at the MCP) can be moved. Only sites on the metacarpal and the phalanges
move: their frames survive the isolation (a wrist body is fused into the world). MoBL's paths have no cylinder
side constraints to keep; instead a result with more moment-arm defects over the finger's range than the
initial path (jumps and sign changes counted on a 1-degree grid, :func:`~exo_gym.model.hands.mobl.arm_defects`)
is refused and the initial path kept, as the parametric hand's wrap constraints refuse a path that slips off
its cylinder. The rule is a net count: a path may trade defects (the shipped FDS optimum removes its PIP
sign loss and gains a steeper fall of its MCP arm over the last degrees, flagged at 86-89 deg).
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
from scipy.optimize import Bounds

from exo_gym.errors import ParameterError, check_range
from exo_gym.fidelity.eq2 import Eq2, Target, optimize_muscle
from exo_gym.model.build import build_model
from exo_gym.model.hands.mobl import MoblHand, arm_defects
from exo_gym.model.hands.parametric import sweep_moment_arms
from exo_gym.model.names import JOINTS
from exo_gym.model.paths import PathOffsets

#: A muscle crosses a joint when its arm exceeds this anywhere in the range [mm] [OWN]: 5-10 % of a finger arm.
CROSS_MM = 0.5


class MoblPathProblem(Eq2):
    """Eq. 2 for one muscle of the MoBL hand: residuals, Jacobian, bounds over its sites' offsets (the interface
    :func:`~exo_gym.fidelity.optimize.optimize_muscle` uses)."""

    def __init__(self, muscle: str, targets: dict, hand: MoblHand, epsilon_mm: float = 2.0):
        self.hand = hand
        self.params = hand.params
        if muscle not in hand.muscles:
            raise ParameterError(
                f"muscle={muscle!r} is not on hand='mobl' with muscles={hand.params.muscles!r}; valid values are "
                f"{', '.join(map(repr, hand.muscles))}"
            )
        self.muscle = muscle
        self.targets = targets
        self.epsilon_mm = check_range("epsilon_mm", epsilon_mm, 0.0, 10.0, lo_open=True)
        bm = build_model(hand, None)
        self.model, self.data = bm.model, mujoco.MjData(bm.model)
        m = self.model
        paths = hand.params.paths or PathOffsets(hand="mobl")
        self.layout: list[tuple[str, str, int]] = []
        x0 = []
        for el in hand.path_sites()[muscle]:
            cur = paths.get(muscle, el, 2)
            for ci in range(2):
                self.layout.append((el, "site", ci))
                x0.append(cur[ci])
        self.x0 = np.array(x0, dtype=float)
        self._site = {el: m.site(el).id for el, _, _ in self.layout}
        self._site_pos0 = m.site_pos.copy()
        self._x_built = self.x0.copy()  # the offsets already in the compiled model
        rom = dict(zip(JOINTS, self.params.finger.rom_deg))
        self.crosses = []
        for j in JOINTS:
            arms = self._arms(j, np.linspace(*rom[j], 25))
            if np.max(np.abs(arms)) > CROSS_MM:
                self.crosses.append(j)
        mid = [float(np.mean(self._arms(j, np.linspace(*rom[j], 25)))) for j in self.crosses]
        self._sign = 1.0 if (self.crosses and mid[0] > 0) else -1.0  # flexor (+) or extensor, by its first joint
        for j in targets:
            if j not in self.crosses:
                raise ParameterError(f"target joint={j!r} is not crossed by {muscle}; valid values are {', '.join(self.crosses)}")
        self.bounds = Bounds(self.x0 - self.epsilon_mm, self.x0 + self.epsilon_mm)
        self.n_evals = 0
        self.defects0 = self.defects(self.x0)

    def _apply(self, x: np.ndarray) -> None:
        m = self.model
        m.site_pos[:] = self._site_pos0
        d = (np.asarray(x, float) - self._x_built) * 1e-3
        for k, (el, _, ci) in enumerate(self.layout):
            m.site_pos[self._site[el], 2 * ci] += d[k]  # ci 0 -> x, 1 -> z

    def _arms(self, joint: str, theta_deg) -> np.ndarray:
        return sweep_moment_arms(self.model, [self.muscle], joint, theta_deg, self.data)[:, 0]

    def model_arms_at(self, joint: str, theta_deg, x: np.ndarray) -> np.ndarray:
        """Moment-arm magnitudes [mm] (flexion positive for a flexor) about ``joint`` at ``theta_deg``."""
        self._apply(x)
        self.n_evals += len(theta_deg)
        return self._arms(joint, np.asarray(theta_deg, float)) * self._sign

    # no smooth wrap constraints on MoBL's paths (module docstring): the defect check replaces them
    def clearance_lower_bounds(self) -> np.ndarray:
        return np.zeros(0)

    def clearances(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(0)

    def defects(self, x: np.ndarray) -> int:
        """Moment-arm jumps and sign changes of this muscle over the finger's range with the path ``x``."""
        self._apply(x)
        return len(arm_defects(self.model, [self.muscle], self.params.finger.rom_deg))

    def acceptable(self, x: np.ndarray) -> str | None:
        """Why ``x`` is refused (None if it is not): it may not add defects to the path."""
        n = self.defects(x)
        return None if n <= self.defects0 else f"the path has {n} moment-arm defects (initial: {self.defects0})"

    def offsets(self, x: np.ndarray, base: PathOffsets | None = None) -> PathOffsets:
        base = base if base is not None else (self.params.paths or PathOffsets(hand="mobl"))
        vals: dict[str, list[float]] = {el: list(base.get(self.muscle, el, 2)) for el, _, _ in self.layout}
        for k, (el, _, ci) in enumerate(self.layout):
            vals[el][ci] = float(round(x[k], 6))
        keep = tuple(e for e in base.entries if e[0] != self.muscle)
        mine = tuple((self.muscle, el, tuple(v)) for el, v in vals.items() if any(abs(c) > 0 for c in v))
        return PathOffsets(keep + mine, hand="mobl")


def mobl_targets(muscle: str, fits: dict, hand: MoblHand, n_grid: int = 19, hold_unfitted: bool = True) -> dict:
    """Grid targets for ``muscle`` from fitted polynomials; crossed joints without a fit held to the model."""
    n_grid = int(check_range("n_grid", n_grid, 3, 500))
    init = MoblPathProblem(muscle, {}, hand)
    rom = dict(zip(JOINTS, hand.params.finger.rom_deg))
    out = {}
    for j in init.crosses:
        f = fits.get(f"{muscle}_{j}")
        lo, hi = rom[j]
        if f is not None:
            a, b = max(f.angle_range_deg[0], lo), min(f.angle_range_deg[1], hi)
            if b < a:
                raise ParameterError(
                    f"fit {muscle} {j}: its angles {f.angle_range_deg} lie outside the model's range {rom[j]} deg"
                )
            th = np.linspace(a, b, n_grid) if b > a else np.array([a])
            out[j] = Target(th, np.asarray(f(th), dtype=float))
        elif hold_unfitted:
            th = np.linspace(lo, hi, n_grid)
            out[j] = Target(th, init.model_arms_at(j, th, init.x0))
    return out


def optimize_mobl_paths(
    fits: dict,
    hand: MoblHand,
    epsilon_mm: float = 2.0,
    muscles: list[str] | None = None,
    n_grid: int = 19,
    hold_unfitted: bool = True,
    maxiter: int = 200,
    progress=None,
):
    """Every muscle of ``hand`` with a fit (or those named), one at a time (seed 000): (offsets, results)."""
    for mus in muscles or ():
        if mus not in hand.muscles:
            raise ParameterError(f"muscle={mus!r} is not on hand='mobl'; valid values are {', '.join(map(repr, hand.muscles))}")
    if muscles and len(set(muscles)) != len(muscles):
        raise ParameterError(
            f"muscle={list(muscles)!r} names a muscle twice; each is optimised once within +/- epsilon of its start"
        )
    todo = list(muscles) if muscles else [m for m in hand.muscles if any(f.muscle == m for f in fits.values())]
    if not todo:
        raise ParameterError("the fits name no muscle of this hand to optimise")
    offsets = hand.params.paths or PathOffsets(hand="mobl")
    results = []
    for mus in todo:
        if not any(f.muscle == mus for f in fits.values()):
            raise ParameterError(f"muscle={mus!r} has no fitted moment arms in the data")
        h = MoblHand(replace(hand.params, paths=offsets if offsets.entries else None))
        targets = mobl_targets(mus, fits, h, n_grid, hold_unfitted)
        prob = MoblPathProblem(mus, targets, h, epsilon_mm)
        r = optimize_muscle(prob, maxiter)
        offsets = prob.offsets(r.x, offsets)
        results.append(r)
        if progress is not None:
            progress(r, offsets)
    return offsets, results
