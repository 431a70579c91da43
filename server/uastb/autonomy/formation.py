"""Formation slots, slot references and consensus control under switching S(t) (seed eqs. 7–10)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_array
from scipy.sparse.csgraph import breadth_first_order, connected_components

from uastb.autonomy.path import PathFrame


@dataclass(frozen=True)
class Slot:
    """Slot of one UAV: along-track offset l (m, + ahead) and cross-track offset d (m, + left)."""

    uav_id: int
    along_m: float
    cross_m: float


class Formation:
    """An ordered set of slots, one per UAV id."""

    def __init__(self, slots: Sequence[Slot]) -> None:
        ids = [s.uav_id for s in slots]
        if len(set(ids)) != len(ids):
            raise ValueError("duplicate uav_id in formation")
        self._slots = tuple(slots)
        self._by_id = {s.uav_id: s for s in self._slots}

    @property
    def slots(self) -> tuple[Slot, ...]:
        return self._slots

    @property
    def uav_ids(self) -> tuple[int, ...]:
        return tuple(s.uav_id for s in self._slots)

    def slot(self, uav_id: int) -> Slot:
        """The slot of `uav_id` (KeyError if it has none)."""
        return self._by_id[uav_id]

    def index_of(self, uav_id: int) -> int:
        """Row of `uav_id` in sensing matrices ordered like `slots`."""
        return self.uav_ids.index(uav_id)

    @classmethod
    def triangle6(cls, spacing_m: float = 300.0) -> Formation:
        """1-2-3 wedge of UAVs 1–6, centroid on the path (algorithms §5.3): row spacing
        h = s√3/2, rows at l = 4h/3, h/3, −2h/3, lateral offsets multiples of s/2."""
        h = spacing_m * math.sqrt(3.0) / 2.0
        rows = ((4 * h / 3, (0.0,)), (h / 3, (0.5, -0.5)), (-2 * h / 3, (1.0, 0.0, -1.0)))
        slots = []
        for along, crosses in rows:
            for c in crosses:
                slots.append(Slot(len(slots) + 1, along, c * spacing_m))
        return cls(slots)


def assign_slots(positions: ArrayLike, slot_points: ArrayLike) -> NDArray[np.intp]:
    """Which slot each UAV takes: the assignment of UAVs (rows of ``positions``) to slots (rows
    of ``slot_points``, at least as many) with the least sum of squared distances.

    Why squared: optimality against swapping any two goals gives (p_i − p_j)·(q_i − q_j) ≥ 0
    for every pair, so UAVs flying straight to their slots and arriving together never come
    closer than min(|p_i − p_j|, |q_i − q_j|)/√2 (Turpin, Michael and Kumar's CAPT bound): with
    slots 300 m apart, no pair has to pass through each other to join — the swap the collision
    reflex and the consensus would otherwise fight over, with the formation stuck.
    """
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    q = np.asarray(slot_points, dtype=float).reshape(-1, 2)
    if len(p) > len(q):
        raise ValueError(f"{len(p)} UAVs for {len(q)} slots")
    cost = ((p[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(p), dtype=np.intp)
    out[rows] = cols
    return out


def slot_reference(
    frame: PathFrame,
    slot: Slot,
    speed_mps: float,
    lookahead_m: float,
    align: str = "slot",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Desired look-ahead point ψ (m) and its velocity ψ̇ (m/s) for `slot` (§2.2, seed eq. 7).

    Slot point q = P + l T + d N moves at q̇ = V[(1 − dκ)T + lκN] (Frenet–Serret, s = s₀ + Vt).
    The look-ahead point is put L ahead of q so that the aircraft, not φ, sits in the slot:
    - align="path": ψ = q + L T, ψ̇ = q̇ + V L κ N (algorithms §2.2 [PROP]; exact on straight legs,
      but on a turn an aircraft flying along q̇ then trails the slot by ≈ L·atan(lκ));
    - align="slot" (default): ψ = q + L ĥ with ĥ = q̇/‖q̇‖ and ψ̇ = q̇ + V κ L ĥ⊥, exact for
      arcs of constant κ (the slot's own heading turns at Vκ); identical to "path" when κ = 0.
    """
    t, n, kappa = frame.T, frame.N, frame.kappa
    q = frame.p + slot.along_m * t + slot.cross_m * n
    a = 1.0 - slot.cross_m * kappa
    b = slot.along_m * kappa
    q_dot = speed_mps * (a * t + b * n)
    if align == "path":
        return q + lookahead_m * t, q_dot + speed_mps * lookahead_m * kappa * n
    if align != "slot":
        raise ValueError("align must be 'slot' or 'path'")
    scale = 1.0 / math.hypot(a, b)
    h = (a * t + b * n) * scale
    h_perp = (a * n - b * t) * scale
    return q + lookahead_m * h, q_dot + speed_mps * kappa * lookahead_m * h_perp


def consensus_correction(
    own_error_m: ArrayLike,
    neighbour_errors_m: Sequence[ArrayLike],
    has_reference: bool,
    kc: ArrayLike,
    gain_per_s: float,
    correction_max_mps: float,
) -> NDArray[np.float64]:
    """Cooperative velocity correction e_i (m/s) from what UAV i holds (seed eqs. 9–10, §2.4).

    u_i = (b_i·0 + Σ_j s_ij K_c x_j)/(b_i + Σ_j s_ij), the sum over i itself (s_ii = 1) and the
    neighbours whose errors arrived; b_i = 1 when i has the reference (virtual leader x₀ ≡ 0).
    e_i = k_c(−x_i + u_i), saturated to ‖e_i‖ ≤ Δv.
    """
    x_i = np.asarray(own_error_m, dtype=float)
    kc_m = np.asarray(kc, dtype=float)
    total = kc_m @ x_i
    for x_j in neighbour_errors_m:
        total = total + kc_m @ np.asarray(x_j, dtype=float)
    u = total / (float(has_reference) + 1.0 + len(neighbour_errors_m))
    e = gain_per_s * (u - x_i)
    norm = float(np.hypot(e[0], e[1]))
    if norm > correction_max_mps:
        e = e * (correction_max_mps / norm)
    return e


def formation_velocity(psi_dot_mps: ArrayLike, correction_mps: ArrayLike) -> NDArray[np.float64]:
    """Desired look-ahead velocity w_i = ψ̇_i + e_i (m/s, seed eq. 8).

    The caller turns w into controls with the look-ahead law of §2.1,
    ``v1, v2 = lookahead_controls(w[0], w[1], theta, L)`` (v₁ = w·(cos θ, sin θ),
    v₂ = w·(−sin θ, cos θ)/L), then saturates v₁ to [v_min, v_max] and v₂ to ±ω_max.
    The tracking error fed to `consensus_correction` is x_i = φ_i − ψ_i with
    φ_i = p_i + L(cos θ_i, sin θ_i).
    """
    return np.asarray(psi_dot_mps, dtype=float) + np.asarray(correction_mps, dtype=float)


class SensingSchedule:
    """Piecewise-constant S(t) and leader access b(t), switching every `period_s` (§2.3, §5.5).

    Matrix k is used on [k T, (k+1) T). Cyclic mode walks the list in order; random mode draws a
    uniform index per period from `rng` in fixed blocks, so the index of period k depends only on
    the generator's seed and k, not on the order of queries. Rows are receivers, columns sources,
    indices 0-based in the order of the formation's slots.
    """

    _BLOCK = 256

    def __init__(
        self,
        matrices: Sequence[ArrayLike],
        leader_access: Sequence[ArrayLike],
        period_s: float,
        mode: str = "cyclic",
        rng: np.random.Generator | None = None,
    ) -> None:
        if not matrices:
            raise ValueError("need at least one sensing matrix")
        mats = [np.asarray(m, dtype=bool) | np.eye(len(m), dtype=bool) for m in matrices]
        for m in mats:
            m.flags.writeable = False
        n = mats[0].shape[0]
        if any(m.shape != (n, n) for m in mats):
            raise ValueError("sensing matrices must all be n×n")
        leaders = [np.array(b, dtype=bool).reshape(n) for b in leader_access]
        for b in leaders:
            b.flags.writeable = False
        if len(leaders) not in (1, len(mats)):
            raise ValueError("leader_access needs one entry, or one per matrix")
        if period_s <= 0.0:
            raise ValueError("period_s must be positive")
        if mode not in ("cyclic", "random"):
            raise ValueError("mode must be 'cyclic' or 'random'")
        if mode == "random" and rng is None:
            raise ValueError("random mode needs an np.random.Generator")
        self._mats = mats
        self._leaders = leaders if len(leaders) == len(mats) else leaders * len(mats)
        self._period = float(period_s)
        self._mode = mode
        self._rng = rng
        self._drawn: list[int] = []

    @property
    def size(self) -> int:
        """Number of UAVs n."""
        return self._mats[0].shape[0]

    @property
    def period_s(self) -> float:
        return self._period

    def index_at(self, t_s: float) -> int:
        """Index of the matrix in force at time t_s (t < 0 counts as period 0)."""
        k = max(0, math.floor(t_s / self._period))
        if self._mode == "cyclic":
            return k % len(self._mats)
        while len(self._drawn) <= k:
            assert self._rng is not None
            self._drawn.extend(self._rng.integers(0, len(self._mats), self._BLOCK).tolist())
        return self._drawn[k]

    def matrix_at(self, t_s: float) -> NDArray[np.bool_]:
        """S(t_s), boolean n×n with s_ii = 1."""
        return self._mats[self.index_at(t_s)]

    def leader_at(self, t_s: float) -> NDArray[np.bool_]:
        """b(t_s): which UAVs hold the reference (virtual leader node 0), boolean (n,)."""
        return self._leaders[self.index_at(t_s)]

    def neighbours(self, i: int, t_s: float) -> list[int]:
        """Sources j ≠ i whose output UAV i receives at t_s (s_ij = 1)."""
        row = self.matrix_at(t_s)[i]
        return [j for j in np.flatnonzero(row).tolist() if j != i]

    def cut_off(self, alive: ArrayLike) -> NDArray[np.bool_]:
        """The UAVs of ``alive`` (boolean (n,)) that the reference can no longer reach: no
        path of the switching graph (the union of every S and b, §2.3: consensus needs a
        spanning tree rooted at the virtual leader in it) leads from the leader to them
        through UAVs alive. Losing a relay UAV cuts off those it relayed to."""
        return unreached_from_leader(self._mats, self._leaders, alive)


def unreached_from_leader(
    matrices: Sequence[ArrayLike], leaders: Sequence[ArrayLike], alive: ArrayLike
) -> NDArray[np.bool_]:
    """Alive UAVs that no path from the virtual leader (node n) reaches in the union graph of
    ``matrices`` (s_ij = 1: an edge j → i) and ``leaders`` (b_i = 1: an edge leader → i), using
    only alive UAVs; boolean (n,)."""
    up = np.asarray(alive, dtype=bool)
    n = up.shape[0]
    union = np.zeros((n, n), dtype=bool)
    for m in matrices:
        union |= np.asarray(m, dtype=bool)
    led = np.zeros(n, dtype=bool)
    for b in leaders:
        led |= np.asarray(b, dtype=bool).reshape(n)
    edges = np.zeros((n + 1, n + 1), dtype=np.int8)  # edges[j, i] = 1: j → i
    edges[:n, :n] = (union & up[:, None] & up[None, :]).T
    edges[n, :n] = led & up
    order = breadth_first_order(csr_array(edges), n, directed=True, return_predecessors=False)
    reached = np.zeros(n + 1, dtype=bool)
    reached[order] = True
    return up & ~reached[:n]


def _source_components(adjacency_in: NDArray[np.bool_]) -> tuple[int, NDArray, NDArray]:
    """SCCs of the digraph j → i for s_ij = 1; returns (count, labels, is_source per component)."""
    s = np.asarray(adjacency_in, dtype=bool)
    graph = csr_array(s.T.astype(np.int8))  # graph[j, i] = 1: edge from source j to receiver i
    count, labels = connected_components(graph, directed=True, connection="strong")
    receivers, sources = np.nonzero(s)
    cross = labels[receivers] != labels[sources]
    has_input = np.zeros(count, dtype=bool)
    has_input[labels[receivers[cross]]] = True
    return count, labels, ~has_input


def is_lower_triangularly_complete(s_matrix: ArrayLike) -> bool:
    """LTC test (§2.3): the digraph j → i (s_ij = 1) has exactly one source strongly connected
    component, i.e. a directed spanning tree."""
    _, _, is_source = _source_components(np.asarray(s_matrix, dtype=bool))
    return int(is_source.sum()) == 1


def augment_with_leader(s_matrix: ArrayLike, leader_access: ArrayLike) -> NDArray[np.bool_]:
    """The (n+1)×(n+1) S̄ with the virtual leader as node 0: row 0 = e₀, column 0 = b (§2.4)."""
    s = np.asarray(s_matrix, dtype=bool)
    n = s.shape[0]
    out = np.zeros((n + 1, n + 1), dtype=bool)
    out[0, 0] = True
    out[1:, 0] = np.asarray(leader_access, dtype=bool).reshape(n)
    out[1:, 1:] = s
    return out


def is_sequentially_complete(
    matrices: Sequence[ArrayLike],
    leader_access: Sequence[ArrayLike] | ArrayLike | None = None,
    window: int | None = None,
) -> bool:
    """Sequential completeness of a switching sequence (§2.3): every run of `window` consecutive
    matrices (default: the whole sequence) has an LTC binary union. With `leader_access` (one b
    per matrix, or a single b for all), the union of the augmented S̄ must be LTC with the virtual
    leader (node 0) as the root."""
    mats = [np.asarray(m, dtype=bool) for m in matrices]
    w = len(mats) if window is None else int(window)
    if not 1 <= w <= len(mats):
        raise ValueError("window must be between 1 and len(matrices)")
    if leader_access is not None:
        b = np.asarray(leader_access, dtype=bool)
        bs = [b] * len(mats) if b.ndim == 1 else list(b)
        mats = [augment_with_leader(m, bk) for m, bk in zip(mats, bs, strict=True)]
    for start in range(len(mats) - w + 1):
        union = np.logical_or.reduce(mats[start : start + w])
        _, labels, is_source = _source_components(union)
        if int(is_source.sum()) != 1:
            return False
        if leader_access is not None and not is_source[labels[0]]:
            return False
    return True
