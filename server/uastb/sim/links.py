"""Link model: decides which messages arrive, when, between the UAVs, the GCS and the environment.

UAV j's state reaches UAV i only while s_ij(t) = 1 in the scenario's sensing/communication matrix
S(t) (rows receive, columns send), within ``range_m`` and unless dropped with probability
``loss``. Everything is delayed by ``latency_s``. The GCS link and the environment's sensing are
not gated by S(t) (S(t) is the inter-UAV formation network); links can be cut by injects.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from uastb.domain.messages import ENV_ID, GCS_ID, Message, StateReport

SensingLookup = Callable[[float], np.ndarray]
"""t_s → the binary n×n matrix S(t) in force (row = receiver, column = source)."""


@dataclass
class LinkModel:
    """Delivers messages with delay and loss; S(t) gates UAV→UAV state reports."""

    uav_ids: tuple[int, ...]
    sensing: SensingLookup | None
    rng: np.random.Generator
    latency_s: float = 0.0
    loss: float = 0.0
    range_m: float | None = None
    cut_links: set[tuple[int, int]] = field(default_factory=set)  # (receiver, source), injected
    _queue: list[tuple[float, int, int, int, Message]] = field(default_factory=list)
    _seq: itertools.count = field(default_factory=itertools.count)
    delivered: int = 0
    dropped: int = 0

    def __post_init__(self) -> None:
        self._index = {uid: k for k, uid in enumerate(self.uav_ids)}

    def send(
        self, t_s: float, source: int, dest: int, msg: Message, *, lossy: bool = False
    ) -> None:
        """Queue one message from ``source`` to ``dest`` (ids; GCS is 0).

        Random ``loss`` applies to ``lossy`` traffic (periodic state reports); commands and their
        answers are taken as delivered reliably (acknowledged and repeated by the link layer).
        Latency applies to everything but the environment's sensing (not a radio link).
        """
        if (dest, source) in self.cut_links:
            self.dropped += 1
            return
        if lossy and self.loss > 0.0 and self.rng.random() < self.loss:
            self.dropped += 1
            return
        self.carry(t_s, source, dest, msg)

    def carry(self, t_s: float, source: int, dest: int, msg: Message) -> None:
        """Move an admitted message to its addressee (in process: straight into the queue)."""
        delay = 0.0 if source == ENV_ID else self.latency_s
        self.enqueue(t_s + delay, source, dest, msg)

    def enqueue(self, deliver_s: float, source: int, dest: int, msg: Message) -> None:
        heapq.heappush(self._queue, (deliver_s, next(self._seq), dest, source, msg))

    def broadcast_state(
        self, t_s: float, report: StateReport, positions: dict[int, tuple[float, float]]
    ) -> None:
        """Send one UAV's state to every UAV that S(t) says hears it, and to the GCS."""
        src = report.uav_id
        self.send(t_s, src, GCS_ID, report, lossy=True)
        s_mat = self.sensing(t_s) if self.sensing is not None else None
        j = self._index[src]
        for dest in self.uav_ids:
            if dest == src:
                continue
            if s_mat is not None and not s_mat[self._index[dest], j]:
                continue
            if self.range_m is not None:
                px, py = positions[src]
                qx, qy = positions[dest]
                if (px - qx) ** 2 + (py - qy) ** 2 > self.range_m**2:
                    continue
            self.send(t_s, src, dest, report, lossy=True)

    def due(self, t_s: float) -> list[tuple[int, Message]]:
        """Pop every message whose delivery time has come, in send order: (dest, message)."""
        return [(dest, msg) for dest, _src, msg in self.due_from(t_s)]

    def due_from(self, t_s: float) -> list[tuple[int, int, Message]]:
        """As ``due``, with the sender: (dest, source, message)."""
        out: list[tuple[int, int, Message]] = []
        q = self._queue
        while q and q[0][0] <= t_s + 1e-9:
            _, _, dest, source, msg = heapq.heappop(q)
            out.append((dest, source, msg))
        self.delivered += len(out)
        return out
