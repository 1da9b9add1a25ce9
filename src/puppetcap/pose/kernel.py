"""The per-frame occlusion solver as numba-compiled array code.

This is the implementation behind :func:`puppetcap.pose.solver.solve_pose` (the algorithm
is described there). Everything here works on plain arrays:

- rig arrays: ``parent (n,) int``, ``dof (n,) int`` (6, 3 or 1), ``axis (n, 3)`` (hinge
  axes), ``offset (n, 3)`` (joint position in the parent's frame, metres), ``limits (n, 2)``
  (hinge range in radians, ``-inf, inf`` when unlimited);
- per frame: ``seen (n,) bool``, ``obs_rot (n, 3, 3)`` and ``obs_pos (n, 3)``
  (``camera_from_segment`` of seen segments), the prior ``prior_joint (n, 3, 3)``
  (``parent_from_child`` rotations; root: ``camera_from_root``), ``prior_valid (n,) bool``
  and ``prior_root (3,)`` (root joint position, used when ``prior_valid[0]``).

Outputs: ``rot (n, 3, 3)``, ``pos (n, 3)`` (camera frame), segment states (0 observed, 1
inferred, 2 predicted, 3 unknown) and the paper flag. The entry points take these grouped
in named tuples (:class:`KernelRig`, :class:`Observed`, :class:`Prior`, :class:`Settings`,
:class:`Solution`). Every function also runs
uninterpreted through its ``py_func`` attribute (the benchmark's plain baseline).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

OBSERVED, INFERRED, PREDICTED, UNKNOWN = 0, 1, 2, 3


class KernelRig(NamedTuple):
    """A rig's arrays: ``parent``, ``dof``, ``axis``, ``offset``, ``limits``.

    Shapes and units in the module docstring.
    """

    parent: np.ndarray
    dof: np.ndarray
    axis: np.ndarray
    offset: np.ndarray
    limits: np.ndarray


class Observed(NamedTuple):
    """The seen segments of a frame (or of frames, with a leading axis).

    ``seen (n,) bool``; ``rot (n, 3, 3)`` and ``pos (n, 3)``, metres: ``camera_from_segment``
    of the seen segments (anything elsewhere).
    """

    seen: np.ndarray
    rot: np.ndarray
    pos: np.ndarray


class Prior(NamedTuple):
    """The prior a frame starts from.

    ``joint (n, 3, 3)`` (``parent_from_child``; root: ``camera_from_root``), ``valid (n,)
    bool`` and ``root (3,)`` (the root joint's position, metres; used if ``valid[0]``).
    """

    joint: np.ndarray
    valid: np.ndarray
    root: np.ndarray


class Settings(NamedTuple):
    """How to solve: the method and the observation noise.

    ``use_paper`` (the paper's closed forms first), ``sigma_p`` (metres) and ``sigma_r``
    (radians) weighting the residuals.
    """

    use_paper: bool
    sigma_p: float
    sigma_r: float


class Solution(NamedTuple):
    """A frame's outputs, written in place.

    ``rot (n, 3, 3)``, ``pos (n, 3)`` (camera frame, metres), ``state (n,)`` (0 observed,
    1 inferred, 2 predicted, 3 unknown), ``paper (n,) bool``.
    """

    rot: np.ndarray
    pos: np.ndarray
    state: np.ndarray
    paper: np.ndarray


class Layout(NamedTuple):
    """One hidden component's parameter layout for the least-squares solver.

    Its ``members`` and ``anchors`` (seen children), the number of hinge anchors, each
    anchor's and member's first parameter column, which members move which anchors, and
    the number of parameters.
    """

    members: np.ndarray
    anchors: np.ndarray
    n_hinge_anchors: int
    anchor_col: np.ndarray
    col_start: np.ndarray
    affects: np.ndarray
    n_params: int


_jit = numba.njit(cache=True, nogil=True)

#: Levenberg-Marquardt iteration cap per start.
MAX_ITERATIONS = 30
#: Convergence: largest parameter step (radians / metres) or relative cost decrease.
STEP_TOL = 1e-10
COST_TOL = 1e-10
#: A recovered segment whose rotation has a larger 1-sigma uncertainty (radians, at the
#: solver's stated marker noise) is not reported as inferred.
MAX_INFERRED_SIGMA = 0.05
#: Tilt (radians) of the extra starts for components containing the root.
START_TILT = 0.4


@_jit
def _skew_mul(w: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = w[1] * v[2] - w[2] * v[1]
    out[1] = w[2] * v[0] - w[0] * v[2]
    out[2] = w[0] * v[1] - w[1] * v[0]
    return out


@_jit
def _exp(v: np.ndarray) -> np.ndarray:
    angle = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    out = np.eye(3)
    if angle < 1e-12:
        out[0, 1] = -v[2]
        out[0, 2] = v[1]
        out[1, 0] = v[2]
        out[1, 2] = -v[0]
        out[2, 0] = -v[1]
        out[2, 1] = v[0]
        return out
    x, y, z = v[0] / angle, v[1] / angle, v[2] / angle
    s, c = np.sin(angle), np.cos(angle)
    t = 1.0 - c
    out[0, 0] = c + x * x * t
    out[0, 1] = x * y * t - z * s
    out[0, 2] = x * z * t + y * s
    out[1, 0] = y * x * t + z * s
    out[1, 1] = c + y * y * t
    out[1, 2] = y * z * t - x * s
    out[2, 0] = z * x * t - y * s
    out[2, 1] = z * y * t + x * s
    out[2, 2] = c + z * z * t
    return out


@_jit
def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    v = np.empty(3)
    v[0] = axis[0] * angle
    v[1] = axis[1] * angle
    v[2] = axis[2] * angle
    return _exp(v)


@_jit
def _quat(m: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr >= m[0, 0] and tr >= m[1, 1] and tr >= m[2, 2]:
        q[0] = 1.0 + tr
        q[1] = m[2, 1] - m[1, 2]
        q[2] = m[0, 2] - m[2, 0]
        q[3] = m[1, 0] - m[0, 1]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        q[0] = m[2, 1] - m[1, 2]
        q[1] = 1.0 + m[0, 0] - m[1, 1] - m[2, 2]
        q[2] = m[0, 1] + m[1, 0]
        q[3] = m[0, 2] + m[2, 0]
    elif m[1, 1] >= m[2, 2]:
        q[0] = m[0, 2] - m[2, 0]
        q[1] = m[0, 1] + m[1, 0]
        q[2] = 1.0 - m[0, 0] + m[1, 1] - m[2, 2]
        q[3] = m[1, 2] + m[2, 1]
    else:
        q[0] = m[1, 0] - m[0, 1]
        q[1] = m[0, 2] + m[2, 0]
        q[2] = m[1, 2] + m[2, 1]
        q[3] = 1.0 - m[0, 0] - m[1, 1] + m[2, 2]
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = 1.0 if q[0] >= 0 else -1.0
    for i in range(4):
        q[i] = sign * q[i] / norm
    return q


@_jit
def _log(m: np.ndarray) -> np.ndarray:
    q = _quat(m)
    s = np.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    out = np.empty(3)
    scale = 2.0 if s < 1e-12 else 2.0 * np.arctan2(s, q[0]) / s
    out[0] = scale * q[1]
    out[1] = scale * q[2]
    out[2] = scale * q[3]
    return out


@_jit
def _hinge_angle(axis: np.ndarray, m: np.ndarray) -> float:
    q = _quat(m)
    along = q[1] * axis[0] + q[2] * axis[1] + q[3] * axis[2]
    angle = 2.0 * np.arctan2(along, q[0])
    if angle > np.pi:
        angle -= 2.0 * np.pi
    return angle


@_jit
def _signed_angle(axis: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    da = a[0] * axis[0] + a[1] * axis[1] + a[2] * axis[2]
    db = b[0] * axis[0] + b[1] * axis[1] + b[2] * axis[2]
    ap = a - da * axis
    bp = b - db * axis
    c = _skew_mul(ap, bp)
    return np.arctan2(c[0] * axis[0] + c[1] * axis[1] + c[2] * axis[2], ap @ bp)


@_jit
def _swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u = u / np.sqrt(u @ u)
    v = v / np.sqrt(v @ v)
    axis = _skew_mul(u, v)
    s = np.sqrt(axis @ axis)
    c = u @ v
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = _skew_mul(u, np.array([1.0, 0.0, 0.0]))
        if np.sqrt(perp @ perp) < 1e-6:
            perp = _skew_mul(u, np.array([0.0, 1.0, 0.0]))
        perp = perp / np.sqrt(perp @ perp)
        return _axis_angle(perp, np.pi)
    return _axis_angle(axis / s, np.arctan2(s, c))


@_jit
def _forward(members, parent, offset, joint, rot, pos):
    for m in members:
        p = parent[m]
        if p < 0:
            rot[m] = joint[m]
        else:
            rot[m] = rot[p] @ joint[m]
            pos[m] = pos[p] + rot[p] @ offset[m]


@_jit
def _residuals(layout, rig, rot, pos, observed, theta, settings):
    members, anchors, n_hinge_anchors, anchor_col, col_start, affects, n_params = layout
    parent, dof, axis, offset, _limits = rig
    _seen, obs_rot, obs_pos = observed
    _use_paper, sigma_p, sigma_r = settings
    n_a = anchors.shape[0]
    rows = 3 * n_a + 3 * n_hinge_anchors
    r = np.empty(rows)
    jac = np.zeros((rows, n_params))
    pred = np.empty((n_a, 3))
    rot_row = -np.ones(n_a, dtype=np.int64)
    row = 3 * n_a
    for i in range(n_a):
        a = anchors[i]
        p = parent[a]
        pred[i] = pos[p] + rot[p] @ offset[a]
        r[3 * i : 3 * i + 3] = (pred[i] - obs_pos[a]) / sigma_p
        if dof[a] == 1:
            pr = rot[p] @ _axis_angle(axis[a], theta[i])
            r[row : row + 3] = _log(pr @ obs_rot[a].T) / sigma_r
            w = rot[p] @ axis[a]
            jac[row : row + 3, anchor_col[i]] = w / sigma_r
            rot_row[i] = row
            row += 3
    for k in range(members.shape[0]):
        m = members[k]
        start = col_start[k]
        n_rot = 1 if dof[m] == 1 else 3
        for j in range(n_rot):
            w = rot[m] @ axis[m] if dof[m] == 1 else rot[m][:, j].copy()
            for i in range(n_a):
                if not affects[k, i]:
                    continue
                jac[3 * i : 3 * i + 3, start + j] = _skew_mul(w, pred[i] - pos[m]) / sigma_p
                if rot_row[i] >= 0:
                    jac[rot_row[i] : rot_row[i] + 3, start + j] = w / sigma_r
        if dof[m] == 6:
            for i in range(n_a):
                if affects[k, i]:
                    for j in range(3):
                        jac[3 * i + j, start + 3 + j] = 1.0 / sigma_p
    return r, jac


@_jit
def _apply(layout, rig, joint, rot, pos, theta, step):
    members, anchors, _n_hinge, anchor_col, col_start, _affects, _n_params = layout
    parent, dof, axis, offset, limits = rig
    for k in range(members.shape[0]):
        m = members[k]
        s = col_start[k]
        if dof[m] == 1:
            angle = _hinge_angle(axis[m], joint[m]) + step[s]
            angle = min(max(angle, limits[m, 0, 0]), limits[m, 0, 1])
            joint[m] = _axis_angle(axis[m], angle)
        else:
            joint[m] = joint[m] @ _exp(step[s : s + 3].copy())
            if dof[m] == 6:
                pos[m] = pos[m] + step[s + 3 : s + 6]
    for i in range(anchors.shape[0]):
        if anchor_col[i] >= 0:
            theta[i] += step[anchor_col[i]]
    _forward(members, parent, offset, joint, rot, pos)


@_jit
def _anchor_thetas(anchors, parent, dof, axis, rot, obs_rot):
    theta = np.zeros(anchors.shape[0])
    for i in range(anchors.shape[0]):
        a = anchors[i]
        if dof[a] == 1:
            theta[i] = _hinge_angle(axis[a], rot[parent[a]].T @ obs_rot[a])
    return theta


@_jit
def _lm(layout, rig, joint, rot, pos, observed, settings, max_iterations):
    anchors, n_params = layout.anchors, layout.n_params
    theta = _anchor_thetas(anchors, rig.parent, rig.dof, rig.axis, rot, observed.rot)
    r, jac = _residuals(layout, rig, rot, pos, observed, theta, settings)
    cost = r @ r
    lam = 1e-3
    for _ in range(max_iterations):
        jtj = jac.T @ jac
        g = jac.T @ r
        a_mat = jtj.copy()
        for i in range(n_params):
            a_mat[i, i] += lam * (jtj[i, i] + 1e-9)
        step = -np.linalg.solve(a_mat, g)
        saved_joint = joint.copy()
        saved_rot = rot.copy()
        saved_pos = pos.copy()
        saved_theta = theta.copy()
        _apply(layout, rig, joint, rot, pos, theta, step)
        r_new, jac_new = _residuals(layout, rig, rot, pos, observed, theta, settings)
        cost_new = r_new @ r_new
        if cost_new <= cost:
            small = np.max(np.abs(step)) < STEP_TOL or cost - cost_new <= COST_TOL * cost
            r, jac, cost = r_new, jac_new, cost_new
            lam = max(lam * 0.2, 1e-12)
            if small or cost < 1e-24:
                break
        else:
            joint[:] = saved_joint
            rot[:] = saved_rot
            pos[:] = saved_pos
            theta[:] = saved_theta
            lam *= 10.0
            if lam > 1e8:
                break
    return cost, jac


@_jit
def _limit_excess(members, dof, limits, joint):
    """Squared excess (in units of 0.05 rad) of 3-DOF members' Euler YXZ angles over limits."""
    total = 0.0
    for m in members:
        if dof[m] != 3:
            continue
        r = joint[m]
        angles = np.empty(3)
        angles[1] = np.arcsin(min(1.0, max(-1.0, -r[1, 2])))
        angles[0] = np.arctan2(r[0, 2], r[2, 2])
        angles[2] = np.arctan2(r[1, 0], r[1, 1])
        for i in range(3):
            excess = max(limits[m, i, 0] - angles[i], angles[i] - limits[m, i, 1], 0.0)
            total += (excess / 0.05) ** 2
    return total


@_jit
def _determined(members, dof, col_start, jac):
    n_params = jac.shape[1]
    out = np.ones(members.shape[0], dtype=np.bool_)
    norms = np.sqrt(np.sum(jac * jac, axis=0))
    tiny = 1e-9 * max(np.max(norms), 1e-300)
    scaled = jac.copy()
    for j in range(n_params):
        if norms[j] > tiny:
            scaled[:, j] /= norms[j]
        else:
            norms[j] = 0.0
            scaled[:, j] = 0.0
    gram = scaled.T @ scaled
    vals, vecs = np.linalg.eigh(gram)
    top = max(vals[-1], 1e-30)
    for k in range(members.shape[0]):
        m = members[k]
        size = 1 if dof[m] == 1 else (3 if dof[m] == 3 else 6)
        s = col_start[k]
        for j in range(s, s + size):
            if norms[j] <= 0:
                out[k] = False
        for e in range(n_params):
            if vals[e] < 1e-10 * top:
                for j in range(s, s + size):
                    if abs(vecs[j, e]) > 1e-4:
                        out[k] = False
    # determinable in principle, but is it determined well? 1-sigma rotation uncertainty
    # from the covariance (J^T J)^-1 of the sigma-weighted fit
    full = jac.T @ jac
    fvals, fvecs = np.linalg.eigh(full)
    ftop = max(fvals[-1], 1e-30)
    for k in range(members.shape[0]):
        if not out[k]:
            continue
        m = members[k]
        size = 1 if dof[m] == 1 else 3
        s = col_start[k]
        block = np.zeros((size, size))
        for e in range(n_params):
            if fvals[e] > 1e-12 * ftop:
                v = fvecs[s : s + size, e]
                block += np.outer(v, v) / fvals[e]
        if np.sqrt(np.max(np.linalg.eigvalsh(block))) > MAX_INFERRED_SIGMA:
            out[k] = False
    return out


@_jit
def _init_root(members, anchors, parent, dof, offset, joint, rot, pos, obs_rot, obs_pos):
    """Place a hidden root so its nearest anchor matches in rotation and position."""
    best, best_depth = 0, 1 << 30
    for i in range(anchors.shape[0]):
        depth, p = 0, parent[anchors[i]]
        while p > 0:
            depth += 1
            p = parent[p]
        score = 2 * depth + (1 if dof[anchors[i]] == 1 else 0)
        if score < best_depth:
            best, best_depth = i, score
    a = anchors[best]
    root_from_anchor = joint[a].copy()
    p = parent[a]
    while p > 0:
        root_from_anchor = joint[p] @ root_from_anchor
        p = parent[p]
    joint[0] = obs_rot[a] @ root_from_anchor.T
    pos[0] = 0.0
    _forward(members, parent, offset, joint, rot, pos)
    pa = parent[a]
    predicted = pos[pa] + rot[pa] @ offset[a]
    pos[0] = obs_pos[a] - predicted
    _forward(members, parent, offset, joint, rot, pos)


@_jit
def _init_from_children(members, anchors, parent, dof, offset, joint, rot, pos, obs_rot, obs_pos):
    """Alternative start: each 3-DOF member turned like its nearest seen descendant."""
    for m in members:
        if dof[m] == 1:
            continue
        best, best_depth = -1, 1 << 30
        for i in range(anchors.shape[0]):
            depth, p = 0, parent[anchors[i]]
            while p >= 0 and p != m:
                depth += 1
                p = parent[p]
            if p == m and depth < best_depth:
                best, best_depth = anchors[i], depth
        if best < 0:
            continue
        if parent[m] < 0:
            joint[m] = obs_rot[best]
        else:
            joint[m] = rot[parent[m]].T @ obs_rot[best]
        _forward(members, parent, offset, joint, rot, pos)
    if parent[members[0]] < 0:
        _init_root(members, anchors, parent, dof, offset, joint, rot, pos, obs_rot, obs_pos)


@_jit
def _paper(
    members, anchors, parent, dof, axis, offset, limits, joint, rot, pos, obs_rot, obs_pos, wahba
):
    """Return the paper's closed forms for one-segment components; False where none applies.

    With ``wahba``, also a 3-DOF segment whose seen children are all ball joints (two or
    more): the rotation best mapping their rig offsets onto the seen joint directions (used
    to start the general solver; the paper has no such case).
    """
    if members.shape[0] != 1 or anchors.shape[0] == 0:
        return False
    j = members[0]
    if dof[j] == 1:
        p = parent[j]
        p_j = pos[p] + rot[p] @ offset[j]
        s_sum, c_sum = 0.0, 0.0
        for k in anchors:
            v = rot[p].T @ (obs_pos[k] - p_j)
            t = _signed_angle(axis[j], offset[k], v)
            s_sum += np.sin(t)
            c_sum += np.cos(t)
        angle = min(max(np.arctan2(s_sum, c_sum), limits[j, 0, 0]), limits[j, 0, 1])
        joint[j] = _axis_angle(axis[j], angle)
        _forward(members, parent, offset, joint, rot, pos)
        return True
    if dof[j] == 3:
        k = -1
        for a in anchors:
            if dof[a] == 1:
                k = a
                break
        if k < 0:
            if not wahba or anchors.shape[0] < 2:
                return False
            p_j = pos[parent[j]] + rot[parent[j]] @ offset[j]
            h = np.zeros((3, 3))
            for a in anchors:
                h += np.outer(offset[a], obs_pos[a] - p_j)
            u, _, vt = np.linalg.svd(h)
            fix = np.eye(3)
            fix[2, 2] = 1.0 if np.linalg.det(vt.T @ u.T) >= 0 else -1.0
            joint[j] = rot[parent[j]].T @ (vt.T @ fix @ u.T)
            _forward(members, parent, offset, joint, rot, pos)
            return True
        p_j = pos[parent[j]] + rot[parent[j]] @ offset[j]
        d_local = obs_rot[k].T @ (obs_pos[k] - p_j)
        t = -_signed_angle(axis[k], offset[k], d_local)
        t = min(max(t, limits[k, 0, 0]), limits[k, 0, 1])
        world = obs_rot[k] @ _axis_angle(axis[k], -t)
        joint[j] = rot[parent[j]].T @ world
        _forward(members, parent, offset, joint, rot, pos)
        return True
    n_a = anchors.shape[0]
    if n_a >= 3:
        local = np.empty((n_a, 3))
        observed = np.empty((n_a, 3))
        for i in range(n_a):
            local[i] = offset[anchors[i]]
            observed[i] = obs_pos[anchors[i]]
        lc = np.zeros(3)
        oc = np.zeros(3)
        for i in range(n_a):
            lc += local[i] / n_a
            oc += observed[i] / n_a
        cross = (local - lc).T @ (observed - oc)
        u, _, vt = np.linalg.svd(cross)
        d = np.linalg.det(vt.T @ u.T)
        fix = np.eye(3)
        fix[2, 2] = 1.0 if d >= 0 else -1.0
        r = vt.T @ fix @ u.T
        joint[0] = r
        pos[0] = oc - r @ lc
    elif n_a == 2:
        a0, a1 = anchors[0], anchors[1]
        start = obs_rot[a0]
        u = start @ (offset[a1] - offset[a0])
        r = _swing(u, obs_pos[a1] - obs_pos[a0]) @ start
        joint[0] = r
        pos[0] = obs_pos[a0] - r @ offset[a0]
    else:
        return False
    _forward(members, parent, offset, joint, rot, pos)
    return True


@_jit
def solve_frame(rig, observed, prior, settings, out):
    """Solve one frame in place (``out``); see the module and the argument tuples.

    ``rig`` a :class:`KernelRig`, ``observed`` an :class:`Observed`, ``prior`` a
    :class:`Prior`, ``settings`` :class:`Settings`, ``out`` a :class:`Solution`.
    """
    parent, dof, axis, offset, limits = rig
    seen, obs_rot, obs_pos = observed
    prior_joint, prior_valid, prior_root = prior
    use_paper = settings.use_paper
    rot, pos, state, paper = out
    n = parent.shape[0]
    joint = prior_joint.copy()
    comp = -np.ones(n, dtype=np.int64)
    n_comp = 0
    for s in range(n):
        paper[s] = False
        if seen[s]:
            rot[s] = obs_rot[s]
            pos[s] = obs_pos[s]
            state[s] = OBSERVED
            continue
        state[s] = UNKNOWN
        rot[s] = np.eye(3)
        pos[s] = 0.0
        if parent[s] >= 0 and not seen[parent[s]]:
            comp[s] = comp[parent[s]]
        else:
            comp[s] = n_comp
            n_comp += 1
    if not seen[0] and prior_valid[0]:
        pos[0] = prior_root
    for c in range(n_comp):
        count = 0
        for s in range(n):
            if comp[s] == c:
                count += 1
        members = np.empty(count, dtype=np.int64)
        count = 0
        for s in range(n):
            if comp[s] == c:
                members[count] = s
                count += 1
        n_anchor = 0
        for s in range(n):
            if seen[s] and parent[s] >= 0 and comp[parent[s]] == c:
                n_anchor += 1
        anchors = np.empty(n_anchor, dtype=np.int64)
        n_anchor = 0
        for s in range(n):
            if seen[s] and parent[s] >= 0 and comp[parent[s]] == c:
                anchors[n_anchor] = s
                n_anchor += 1
        has_root = parent[members[0]] < 0
        if n_anchor == 0:
            all_prior = True
            for m in members:
                if not prior_valid[m]:
                    all_prior = False
            if all_prior:
                _forward(members, parent, offset, joint, rot, pos)
                for m in members:
                    state[m] = PREDICTED
            continue
        # parameter layout
        col_start = np.empty(count, dtype=np.int64)
        n_params = 0
        for k in range(count):
            col_start[k] = n_params
            d = dof[members[k]]
            n_params += 1 if d == 1 else (3 if d == 3 else 6)
        anchor_col = -np.ones(n_anchor, dtype=np.int64)
        n_hinge = 0
        for i in range(n_anchor):
            if dof[anchors[i]] == 1:
                anchor_col[i] = n_params
                n_params += 1
                n_hinge += 1
        affects = np.zeros((count, n_anchor), dtype=np.bool_)
        for i in range(n_anchor):
            p = parent[anchors[i]]
            while p >= 0 and comp[p] == c:
                for k in range(count):
                    if members[k] == p:
                        affects[k, i] = True
                p = parent[p]
        if has_root and not prior_valid[0]:
            _init_root(members, anchors, parent, dof, offset, joint, rot, pos, obs_rot, obs_pos)
        else:
            _forward(members, parent, offset, joint, rot, pos)
        closed = _paper(
            members,
            anchors,
            parent,
            dof,
            axis,
            offset,
            limits,
            joint,
            rot,
            pos,
            obs_rot,
            obs_pos,
            not use_paper,
        )
        if closed and use_paper:
            for m in members:
                state[m] = INFERRED
                paper[m] = True
            continue
        start_joint = joint.copy()
        start_pos = pos.copy()
        start_rot = rot.copy()
        # a closed-form start is in the right basin; otherwise try several starts
        n_starts = 1 if closed else (4 if has_root else 2)
        best_cost = np.inf
        best_jac = np.zeros((1, n_params))
        best_joint = joint.copy()
        best_rot = rot.copy()
        best_pos = pos.copy()
        for start in range(n_starts):
            joint_s = start_joint.copy()
            rot_s = start_rot.copy()
            pos_s = start_pos.copy()
            if start == 1:
                # members turned like their nearest seen descendants
                _init_from_children(
                    members, anchors, parent, dof, offset, joint_s, rot_s, pos_s, obs_rot, obs_pos
                )
            elif start >= 2:
                # the root tilted forward / back about its x axis: the mirror-like local
                # minimum of a humanoid's hidden pelvis is a pitch
                turn = np.zeros(3)
                turn[0] = START_TILT if start % 2 == 0 else -START_TILT
                joint_s[0] = joint_s[0] @ _exp(turn)
                _forward(members, parent, offset, joint_s, rot_s, pos_s)
            layout = Layout(members, anchors, n_hinge, anchor_col, col_start, affects, n_params)
            cost, jac = _lm(layout, rig, joint_s, rot_s, pos_s, observed, settings, MAX_ITERATIONS)
            # among starts, joint limits of ball joints break ties (soft, 0.05 rad scale)
            cost = cost + _limit_excess(members, dof, limits, joint_s)
            if cost < best_cost:
                best_cost, best_jac = cost, jac
                best_joint, best_rot, best_pos = joint_s, rot_s, pos_s
            if best_cost < 1e-12 * n_anchor:
                break
        for m in members:
            joint[m] = best_joint[m]
            rot[m] = best_rot[m]
            pos[m] = best_pos[m]
        jac = best_jac
        determined = _determined(members, dof, col_start, jac)
        for k in range(count):
            m = members[k]
            if determined[k]:
                state[m] = INFERRED
            elif prior_valid[m]:
                state[m] = PREDICTED
    for s in range(n):
        p = parent[s]
        if p >= 0 and state[p] > state[s] and state[s] != OBSERVED:
            state[s] = state[p]


@_jit
def solve_frames(rig, observed, settings):
    """Solve frames independently (keyframe mode, no prior).

    ``observed`` an :class:`Observed` with a leading frame axis: ``seen (F, n)``, ``rot
    (F, n, 3, 3)``, ``pos (F, n, 3)``; returns ``rot (F, n, 3, 3)``, ``pos (F, n, 3)``,
    ``state (F, n)``, ``paper (F, n)``.
    """
    seen, obs_rot, obs_pos = observed
    n_frames, n = seen.shape
    rot = np.empty((n_frames, n, 3, 3))
    pos = np.empty((n_frames, n, 3))
    state = np.empty((n_frames, n), dtype=np.int64)
    paper = np.empty((n_frames, n), dtype=np.bool_)
    prior_joint = np.empty((n, 3, 3))
    for s in range(n):
        prior_joint[s] = np.eye(3)
    prior_valid = np.zeros(n, dtype=np.bool_)
    prior_root = np.zeros(3)
    for f in range(n_frames):
        solve_frame(
            rig,
            Observed(seen[f], obs_rot[f], obs_pos[f]),
            Prior(prior_joint, prior_valid, prior_root),
            settings,
            Solution(rot[f], pos[f], state[f], paper[f]),
        )
    return rot, pos, state, paper


@_jit
def _euler_yxz(r):
    """Euler YXZ ``(y, x, z)`` of ``r = Ry Rx Rz``; at ``cos x = 0``, ``z = 0``."""
    out = np.empty(3)
    s = min(1.0, max(-1.0, -r[1, 2]))
    out[1] = np.arcsin(s)
    if np.sqrt(max(0.0, 1.0 - s * s)) < 1e-9:
        out[0] = np.arctan2(-r[2, 0], r[0, 0])
        out[2] = 0.0
    else:
        out[0] = np.arctan2(r[0, 2], r[2, 2])
        out[2] = np.arctan2(r[1, 0], r[1, 1])
    return out


@_jit
def assemble(parent, dof, axis, rot, pos, seg_state):
    """Per-frame outputs from segment poses, for frames ``(F, n, ...)``.

    Returns ``camera_from_segment (F, n, 4, 4)``, ``parent_from_child (F, n, 4, 4)``,
    ``angles (F, n, 3)`` (YXZ; hinges ``(angle, 0, 0)``), ``quaternions (F, n, 4)`` and
    joint states ``(F, n)``; NaN where unknown.
    """
    n_frames, n = seg_state.shape
    cfs = np.full((n_frames, n, 4, 4), np.nan)
    pfc = np.full((n_frames, n, 4, 4), np.nan)
    angles = np.full((n_frames, n, 3), np.nan)
    quats = np.full((n_frames, n, 4), np.nan)
    joint_state = seg_state.copy()
    for f in range(n_frames):
        for s in range(n):
            if seg_state[f, s] == UNKNOWN:
                continue
            cfs[f, s, :3, :3] = rot[f, s]
            cfs[f, s, :3, 3] = pos[f, s]
            cfs[f, s, 3, :3] = 0.0
            cfs[f, s, 3, 3] = 1.0
        for s in range(n):
            p = parent[s]
            if p >= 0 and seg_state[f, p] > joint_state[f, s]:
                joint_state[f, s] = seg_state[f, p]
            if joint_state[f, s] == UNKNOWN:
                continue
            if p < 0:
                r = rot[f, s].copy()
                t = pos[f, s].copy()
            else:
                r = rot[f, p].T @ rot[f, s]
                t = rot[f, p].T @ (pos[f, s] - pos[f, p])
            pfc[f, s, :3, :3] = r
            pfc[f, s, :3, 3] = t
            pfc[f, s, 3, :3] = 0.0
            pfc[f, s, 3, 3] = 1.0
            q = _quat(r)
            quats[f, s] = q
            if dof[s] == 1:
                angles[f, s, 0] = _hinge_angle(axis[s], r)
                angles[f, s, 1] = 0.0
                angles[f, s, 2] = 0.0
            else:
                angles[f, s] = _euler_yxz(r)
    return cfs, pfc, angles, quats, joint_state
