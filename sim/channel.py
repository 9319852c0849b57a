"""Room: simulation. Simulated water between a surface node and the glider: round-trip travel times
(no ROS).

The measured round-trip time follows the report's equation (1) (Techy, Morgansen & Woolsey
2010, Sec. 2.1): t_RTT = t_TAT + 2 R / c + ε. Here the glider moves during the trip: the
outbound ping reaches it at t_a with |node − g(t_a)| = c·(t_a − t_ping); it answers TAT later
from g(t_a + TAT); the reply travels back to the (static during the trip) node. Added to that:
Gaussian timing noise, occasional multipath (a later, reflected arrival detected instead of
the direct one), losses near the surface, both lockouts and the ranging window (Sec. 2.3).

Every call draws the same number of random numbers whatever happens, so a given seed and call
order always give the same replies.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from lbl_estimator.constants import (
    DROPOUT_PROBABILITY,
    GLIDER_LOCKOUT_S,
    MULTIPATH_MEAN_DELAY_S,
    MULTIPATH_PROBABILITY,
    NODE_LOCKOUT_S,
    RTT_VARIANCE_S2,
    SOUND_SPEED_MPS,
    SURFACE_LOSS_DEPTH_M,
    SURFACE_LOSS_PROBABILITY,
    TAT_S,
    WINDOW_S,
)
from lbl_estimator.errors import ConfigError

__all__ = [
    "AcousticChannel",
    "ChannelConfig",
    "ChannelReply",
    "GliderTrack",
    "LossReason",
    "SoundSpeedModel",
]

#: time t (s) -> glider (north m, east m, depth m positive down)
GliderTrack = Callable[[float], tuple[float, float, float]]

_ARRIVAL_TOLERANCE_S = 1e-9
_MAX_ITERATIONS = 50


@runtime_checkable
class SoundSpeedModel(Protocol):
    """Anything with the estimator's sound-speed method (duck typing, nothing imported)."""

    def effective_speed_mps(self, depth_a_m: float, depth_b_m: float) -> float:
        """Effective (harmonic-mean) speed between two depths (m, positive down), m/s."""
        ...


@dataclass(frozen=True, slots=True, kw_only=True)
class ChannelConfig:
    """Acoustic channel parameters; defaults from the report where it gives them.

    Attributes:
        tat_s: Glider turn-around time, s (report Sec. 2.3: 20 ms).
        sound_speed: Constant speed in m/s (report App. A: 1480 m/s in Port Susan), or an
            object with ``effective_speed_mps(depth_a_m, depth_b_m)``.
        timing_noise_s: σ of the white timing error, s (App. A: σ²_RTT = 1.868 ms²).
        multipath_probability: Chance the detected reply is a reflected arrival.
        multipath_mean_delay_s: Mean extra delay of a reflected arrival (exponential), s.
        surface_loss_depth_m: Glider shallower than this loses replies (Sec. 2.1: 20 m).
        surface_loss_probability: Chance of losing a reply while shallower.
        dropout_probability: Chance of losing a reply at any depth.
        node_lockout_s: The node ignores detections earlier than this after its ping, s (0.4).
        glider_lockout_s: The glider ignores interrogations arriving within this time of the
            last one it answered, s (3.5).
        window_s: A reply arriving later than this after the ping is lost, s (4.0).
    """

    tat_s: float = TAT_S
    sound_speed: float | SoundSpeedModel = SOUND_SPEED_MPS
    timing_noise_s: float = math.sqrt(RTT_VARIANCE_S2)
    multipath_probability: float = MULTIPATH_PROBABILITY
    multipath_mean_delay_s: float = MULTIPATH_MEAN_DELAY_S
    surface_loss_depth_m: float = SURFACE_LOSS_DEPTH_M
    surface_loss_probability: float = SURFACE_LOSS_PROBABILITY
    dropout_probability: float = DROPOUT_PROBABILITY
    node_lockout_s: float = NODE_LOCKOUT_S
    glider_lockout_s: float = GLIDER_LOCKOUT_S
    window_s: float = WINDOW_S

    def __post_init__(self) -> None:
        for name in (
            "tat_s",
            "timing_noise_s",
            "multipath_mean_delay_s",
            "surface_loss_depth_m",
            "node_lockout_s",
            "glider_lockout_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(name, f"must be finite and >= 0, got {value}")
        for name in ("multipath_probability", "surface_loss_probability", "dropout_probability"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(name, f"must be a probability in [0, 1], got {value}")
        if not (math.isfinite(self.window_s) and self.window_s > self.node_lockout_s):
            raise ConfigError("window_s", f"must exceed node_lockout_s, got {self.window_s}")
        if isinstance(self.sound_speed, int | float):
            if not (math.isfinite(self.sound_speed) and self.sound_speed > 0):
                raise ConfigError("sound_speed", f"must be > 0 m/s, got {self.sound_speed}")
        elif not isinstance(self.sound_speed, SoundSpeedModel):
            raise ConfigError(
                "sound_speed", "must be m/s or have effective_speed_mps(depth_a_m, depth_b_m)"
            )


class LossReason(enum.Enum):
    """Why a reply did not reach the deck box. Values are stable strings for logs."""

    GLIDER_LOCKOUT = "glider_lockout"
    NEAR_SURFACE = "near_surface"
    DROPOUT = "dropout"
    NODE_LOCKOUT = "node_lockout"
    BEYOND_WINDOW = "beyond_window"


@dataclass(frozen=True, slots=True)
class ChannelReply:
    """The outcome of one interrogation.

    Attributes:
        rtt_s: Round-trip time the deck box measures (or would have, when lost), s.
        arrival_time_s: Ping time + rtt_s, s.
        is_multipath: The arrival is a reflected one (rtt too long).
        lost_reason: None when the reply is delivered.
    """

    rtt_s: float
    arrival_time_s: float
    is_multipath: bool
    lost_reason: LossReason | None

    @property
    def delivered(self) -> bool:
        """True when the deck box reports this reply."""
        return self.lost_reason is None


class AcousticChannel:
    """Round trips between surface nodes and one glider; remembers the glider's lockout."""

    def __init__(self, config: ChannelConfig, seed: int) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._last_answered_s: float | None = None  # arrival time of the last answered ping
        self._last_ping_s: float | None = None  # latest ping time seen

    def _speed_mps(self, z_a_m: float, z_b_m: float) -> float:
        speed = self.config.sound_speed
        if isinstance(speed, int | float):
            return float(speed)
        return float(speed.effective_speed_mps(z_a_m, z_b_m))

    def _one_way_s(
        self, node_ned: tuple[float, float, float], glider_ned: tuple[float, float, float]
    ) -> float:
        return math.dist(node_ned, glider_ned) / self._speed_mps(node_ned[2], glider_ned[2])

    def interrogate(
        self,
        node_id: int,
        ping_time_s: float,
        node_ned: tuple[float, float, float],
        glider_position_at: GliderTrack,
    ) -> ChannelReply:
        """One ping from the node at (north, east, depth) m to the glider on its track.

        ``node_id`` names the node in error messages only; lockouts are the glider's (one
        interrogation frequency for all nodes) and the node's own (applied to this ping).
        Pings come in time order (overlapping windows of different nodes are fine).

        Raises:
            ConfigError: when ping time goes backwards by more than a window, or the glider
                track moves so fast (near c) that the outbound arrival does not converge.
        """
        cfg = self.config
        if self._last_ping_s is not None and ping_time_s < self._last_ping_s - cfg.window_s:
            raise ConfigError(
                "ping_time_s",
                f"node {node_id}: ping at {ping_time_s} s goes back more than a window before"
                f" the previous ping at {self._last_ping_s} s",
            )
        self._last_ping_s = max(ping_time_s, self._last_ping_s or ping_time_s)
        noise = self._rng.standard_normal()
        multipath_u, delay_u, surface_u, dropout_u = self._rng.random(4)
        # outbound: fixed point t_a = t_ping + |node - g(t_a)| / c (contraction, v << c)
        arrival_s = ping_time_s + self._one_way_s(node_ned, glider_position_at(ping_time_s))
        for _ in range(_MAX_ITERATIONS):
            updated = ping_time_s + self._one_way_s(node_ned, glider_position_at(arrival_s))
            converged = abs(updated - arrival_s) < _ARRIVAL_TOLERANCE_S
            arrival_s = updated
            if converged:
                break
        else:
            raise ConfigError(
                "glider_position_at", f"node {node_id}: outbound arrival did not converge"
            )
        glider_at_arrival = glider_position_at(arrival_s)
        reply_from = glider_position_at(arrival_s + cfg.tat_s)
        rtt_s = (arrival_s - ping_time_s) + cfg.tat_s + self._one_way_s(node_ned, reply_from)
        rtt_s += cfg.timing_noise_s * noise
        is_multipath = multipath_u < cfg.multipath_probability
        if is_multipath:
            rtt_s += -cfg.multipath_mean_delay_s * math.log1p(-delay_u)  # exponential delay
        lost = self._loss(arrival_s, glider_at_arrival[2], surface_u, dropout_u, rtt_s)
        return ChannelReply(rtt_s, ping_time_s + rtt_s, is_multipath, lost)

    def _loss(
        self,
        arrival_s: float,
        glider_depth_m: float,
        surface_u: float,
        dropout_u: float,
        rtt_s: float,
    ) -> LossReason | None:
        cfg = self.config
        last = self._last_answered_s
        if last is not None and arrival_s - last < cfg.glider_lockout_s:
            return LossReason.GLIDER_LOCKOUT
        # near the surface the ping is taken as not heard, so the glider's lockout is not armed
        if glider_depth_m < cfg.surface_loss_depth_m and surface_u < cfg.surface_loss_probability:
            return LossReason.NEAR_SURFACE
        if dropout_u < cfg.dropout_probability:
            return LossReason.DROPOUT
        self._last_answered_s = arrival_s
        if rtt_s < cfg.node_lockout_s:
            return LossReason.NODE_LOCKOUT
        if rtt_s > cfg.window_s:
            return LossReason.BEYOND_WINDOW
        return None
