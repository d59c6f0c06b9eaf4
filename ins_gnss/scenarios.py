"""Motion profiles for the simulator: smooth speed, heading, flight-path and attitude histories.

A profile is a set of scalar histories of the time since the start, tau (s), each a constant
plus a sum of *events*, smooth steps of size delta over [start, start + duration]:

    x(tau) = x0 + sum_k delta_k S((tau - start_k) / T_k),   S(s) = 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7

S is the septic smoothstep (S(0) = 0, S(1) = 1, S', S'', S''' vanish at both ends), so every
history is C3 and piecewise polynomial, with exact derivatives

    S'(s) = 140 s^3 (1 - s)^3,      S''(s) = 420 s^2 (1 - s)^2 (1 - 2 s).

The histories (rad, m/s) are: speed v, heading psi (the direction of motion, from local north),
flight-path angle gamma (the road grade for a car), pitch offset alpha (angle of attack) and a
constant roll offset. From them (simulate.py builds the kinematics):

    v_eb^n = v (cos gamma cos psi, cos gamma sin psi, -sin gamma)        local NED velocity
    yaw = psi,   pitch = gamma + alpha,
    roll = roll0 + atan(k_roll v psi' / g_ref)                            k_roll = 1: coordinated turn

A car has k_roll < 0 (a small body roll out of the turn), an aircraft k_roll = 1. Event start
and end times are the profile's breakpoints: inside each piece every history is analytic, so a
quadrature that splits at the breakpoints is as accurate as for a polynomial.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .units import DEG  # noqa: F401 (scenarios.DEG: rad per degree)
from .units import STANDARD_GRAVITY as G_REF   # m/s^2: the g of the coordinated-turn roll

QUANTITIES = ("speed", "heading", "gamma", "alpha")


def smoothstep(s):
    """S(s), S'(s), S''(s) of the septic smoothstep for s in [0, 1] (arrays)."""
    s2 = s * s
    u = 1.0 - s
    S = s2 * s2 * (35.0 - 84.0 * s + 70.0 * s2 - 20.0 * s2 * s)
    dS = 140.0 * s2 * s * u * u * u
    ddS = 420.0 * s2 * u * u * (1.0 - 2.0 * s)
    return S, dS, ddS


@dataclass(frozen=True)
class Event:
    """A smooth step of `delta` (rad or m/s) in `quantity` over [start, start + duration] (s)."""
    quantity: str
    start: float
    duration: float
    delta: float


@dataclass(frozen=True)
class ProfileSample:
    """Histories and derivatives at times tau (arrays, rad, rad/s, rad/s^2, m/s, m/s^2)."""
    speed: np.ndarray
    speed_dot: np.ndarray
    heading: np.ndarray
    heading_dot: np.ndarray
    heading_ddot: np.ndarray
    gamma: np.ndarray
    gamma_dot: np.ndarray
    roll: np.ndarray
    roll_dot: np.ndarray
    pitch: np.ndarray
    pitch_dot: np.ndarray


@dataclass(frozen=True)
class Profile:
    """A motion profile: initial values, events and the roll law (see the module docstring)."""
    name: str
    initial: dict            # quantity -> value at tau <= first event (rad, m/s)
    events: tuple            # of Event
    roll0: float = 0.0       # rad, constant roll offset
    k_roll: float = 0.0      # roll = roll0 + atan(k_roll v psi' / g_ref)

    def breakpoints(self, tau_min=-math.inf, tau_max=math.inf):
        """Sorted unique event start/end times (s) within [tau_min, tau_max]."""
        points = [e.start for e in self.events] + [e.start + e.duration for e in self.events]
        points = np.unique(np.array(points, dtype=float))
        return points[(points >= tau_min) & (points <= tau_max)]

    def _history(self, quantity, tau_sorted, derivatives):
        """x, x', x'' of one quantity at sorted tau (s)."""
        n = tau_sorted.size
        x = np.full(n, float(self.initial.get(quantity, 0.0)))
        dx = np.zeros(n)
        ddx = np.zeros(n) if derivatives > 1 else None
        steps = np.zeros(n + 1)
        for event in self.events:
            if event.quantity != quantity:
                continue
            end = event.start + event.duration
            i0 = np.searchsorted(tau_sorted, event.start, side="left")
            i1 = np.searchsorted(tau_sorted, end, side="left")
            steps[i1] += event.delta                  # tau >= end: the whole step
            if i1 > i0:
                s = (tau_sorted[i0:i1] - event.start) / event.duration
                S, dS, ddS = smoothstep(s)
                x[i0:i1] += event.delta * S
                dx[i0:i1] += event.delta / event.duration * dS
                if ddx is not None:
                    ddx[i0:i1] += event.delta / event.duration ** 2 * ddS
        x += np.cumsum(steps[:-1])
        return x, dx, ddx

    def evaluate(self, tau) -> ProfileSample:
        """All histories at times tau (s since the start; any shape, any order)."""
        tau = np.asarray(tau, dtype=float)
        flat = tau.ravel()
        order = None
        if flat.size > 1 and np.any(np.diff(flat) < 0):
            order = np.argsort(flat, kind="stable")
            flat = flat[order]
        v, v_dot, _ = self._history("speed", flat, 1)
        psi, psi_dot, psi_ddot = self._history("heading", flat, 2)
        gamma, gamma_dot, _ = self._history("gamma", flat, 1)
        alpha, alpha_dot, _ = self._history("alpha", flat, 1)
        # roll = roll0 + atan(u), u = k v psi' / g; roll' = u' / (1 + u^2)
        u = self.k_roll * v * psi_dot / G_REF
        u_dot = self.k_roll * (v_dot * psi_dot + v * psi_ddot) / G_REF
        roll = self.roll0 + np.arctan(u)
        roll_dot = u_dot / (1.0 + u * u)
        values = dict(speed=v, speed_dot=v_dot, heading=psi, heading_dot=psi_dot,
                      heading_ddot=psi_ddot, gamma=gamma, gamma_dot=gamma_dot, roll=roll,
                      roll_dot=roll_dot, pitch=gamma + alpha, pitch_dot=gamma_dot + alpha_dot)
        if order is not None:
            inverse = np.empty_like(order)
            inverse[order] = np.arange(order.size)
            values = {k: a[inverse] for k, a in values.items()}
        return ProfileSample(**{k: a.reshape(tau.shape) for k, a in values.items()})


def _repeat(cycle, first_start, period, duration):
    """Events of `cycle` (tuples quantity, start, duration, delta relative to the cycle start)
    repeated every `period` s from `first_start` until the cycle start passes `duration`."""
    events = []
    start = first_start
    while start <= duration:
        events.extend(Event(q, start + s, d, delta) for q, s, d, delta in cycle)
        start += period
    return events


# A car: 20 s at rest, then a 148 s cycle of accelerations, turns both ways, a hill (up and
# down, grade up to 6 %), braking and a stop. Speeds 0-25 m/s, lateral accelerations <= 6 m/s^2.
CAR_START = 20.0
CAR_CYCLE = (
    ("speed", 0.0, 8.0, 12.0),            # pull away 0 -> 12 m/s
    ("heading", 12.0, 10.0, 90 * DEG),    # right turn
    ("speed", 25.0, 10.0, 13.0),          # 12 -> 25 m/s
    ("gamma", 30.0, 5.0, 0.06),           # climb
    ("gamma", 45.0, 8.0, -0.10),          # over the crest into a descent
    ("gamma", 68.0, 5.0, 0.04),           # level again
    ("heading", 62.0, 12.0, -60 * DEG),   # left turn at 25 m/s
    ("speed", 78.0, 6.0, -15.0),          # braking 25 -> 10 m/s
    ("heading", 86.0, 14.0, -120 * DEG),  # tight left turn
    ("heading", 102.0, 6.0, 45 * DEG),    # right turn
    ("speed", 110.0, 6.0, 10.0),          # 10 -> 20 m/s
    ("heading", 118.0, 5.0, 30 * DEG),    # S-bend
    ("heading", 124.0, 5.0, -30 * DEG),
    ("speed", 132.0, 8.0, -20.0),         # stop, then 8 s at rest
)
CAR_PERIOD = 148.0

# An aircraft: 20 s at rest on the runway, take-off roll to 70 m/s, rotation and climb to 85 m/s,
# then a 330 s cycle of banked coordinated turns (bank up to ~45 deg), descents and climbs.
AIRCRAFT_TAKEOFF = (
    ("speed", 20.0, 30.0, 70.0),          # take-off roll
    ("alpha", 44.0, 4.0, 0.05),           # rotation
    ("gamma", 47.0, 6.0, 0.10),           # lift-off, climb at 5.7 deg
    ("speed", 50.0, 15.0, 15.0),          # 70 -> 85 m/s
    ("alpha", 90.0, 8.0, -0.015),         # cruise angle of attack
    ("gamma", 95.0, 8.0, -0.10),          # level off
)
AIRCRAFT_START = 110.0
AIRCRAFT_CYCLE = (
    ("heading", 0.0, 75.0, 180 * DEG),    # right 180 deg turn, bank ~39 deg
    ("gamma", 80.0, 6.0, -0.06),          # descent
    ("speed", 80.0, 20.0, -15.0),         # 85 -> 70 m/s
    ("heading", 95.0, 40.0, -90 * DEG),   # descending left turn
    ("gamma", 140.0, 6.0, 0.06),          # level
    ("gamma", 150.0, 6.0, 0.08),          # climb
    ("speed", 150.0, 20.0, 25.0),         # 70 -> 95 m/s
    ("gamma", 200.0, 6.0, -0.08),         # level
    ("heading", 205.0, 60.0, -135 * DEG),  # left turn, bank ~40 deg
    ("gamma", 270.0, 6.0, -0.05),         # descent
    ("speed", 270.0, 15.0, -10.0),        # 95 -> 85 m/s
    ("gamma", 290.0, 6.0, 0.05),          # level
    ("heading", 300.0, 20.0, 45 * DEG),   # right turn
)
AIRCRAFT_PERIOD = 330.0


# A slow ground robot: 20 s at rest, then a 120 s cycle at walking speed (<= 1.5 m/s) with
# turns on the move, gentle ramps (5 %), stops and turns in place (heading changes at rest: the
# robot spins about its vertical axis at up to 55 deg/s), no body roll.
ROBOT_START = 20.0
ROBOT_CYCLE = (
    ("speed", 0.0, 4.0, 1.2),             # start 0 -> 1.2 m/s
    ("heading", 10.0, 6.0, 90 * DEG),     # right turn on the move
    ("gamma", 20.0, 4.0, 0.05),           # up a ramp
    ("gamma", 30.0, 4.0, -0.05),          # level again
    ("heading", 38.0, 8.0, -135 * DEG),   # left turn
    ("speed", 50.0, 3.0, -1.2),           # stop
    ("heading", 55.0, 6.0, 180 * DEG),    # turn in place
    ("speed", 64.0, 4.0, 0.8),            # 0 -> 0.8 m/s
    ("heading", 72.0, 5.0, 60 * DEG),     # S-bend
    ("heading", 80.0, 5.0, -60 * DEG),
    ("speed", 90.0, 3.0, 0.7),            # 0.8 -> 1.5 m/s
    ("heading", 96.0, 10.0, -90 * DEG),   # left turn
    ("speed", 110.0, 4.0, -1.5),          # stop, 6 s at rest
)
ROBOT_PERIOD = 120.0

# A pedestrian pushing a cart (or a slow, smooth ground robot): 20 s at rest, then a 75 s cycle at
# walking speeds, 0.5-1.2 m/s, with gentle turns (<= 12 deg/s), straight stretches at constant
# speed (rest to an IMU: only GNSS tells them apart) and a 6 s stop. No body roll.
CART_START = 20.0
CART_CYCLE = (
    ("speed", 0.0, 4.0, 0.8),             # start 0 -> 0.8 m/s
    ("heading", 6.0, 8.0, 45 * DEG),      # gentle right turn
    ("speed", 16.0, 5.0, 0.4),            # 0.8 -> 1.2 m/s
    ("heading", 24.0, 12.0, -90 * DEG),   # left turn
    ("speed", 40.0, 5.0, -0.7),           # 1.2 -> 0.5 m/s, then straight for 5 s
    ("heading", 50.0, 10.0, 30 * DEG),    # a slow turn, then straight for 6 s
    ("speed", 66.0, 3.0, -0.5),           # stop, then 6 s at rest
)
CART_PERIOD = 75.0


def car(duration, heading0=35.0 * DEG):
    """The car profile over [0, duration] s (see CAR_CYCLE)."""
    return Profile("car", {"heading": heading0},
                   tuple(_repeat(CAR_CYCLE, CAR_START, CAR_PERIOD, duration)),
                   roll0=0.2 * DEG, k_roll=-0.05)


def aircraft(duration, heading0=75.0 * DEG):
    """The aircraft profile over [0, duration] s (see AIRCRAFT_TAKEOFF, AIRCRAFT_CYCLE)."""
    events = [Event(*e) for e in AIRCRAFT_TAKEOFF]
    events += _repeat(AIRCRAFT_CYCLE, AIRCRAFT_START, AIRCRAFT_PERIOD, duration)
    return Profile("aircraft", {"heading": heading0}, tuple(events), k_roll=1.0)


def robot(duration, heading0=120.0 * DEG):
    """The slow ground-robot profile over [0, duration] s (see ROBOT_CYCLE)."""
    return Profile("robot", {"heading": heading0},
                   tuple(_repeat(ROBOT_CYCLE, ROBOT_START, ROBOT_PERIOD, duration)))


def cart(duration, heading0=120.0 * DEG):
    """The pushed-cart profile over [0, duration] s (see CART_CYCLE): slow, smooth motion whose
    straight stretches are rest to an IMU (the stop detector's hard case)."""
    return Profile("cart", {"heading": heading0},
                   tuple(_repeat(CART_CYCLE, CART_START, CART_PERIOD, duration)))


def stationary(duration, roll=0.3 * DEG, pitch=0.5 * DEG, yaw=30.7 * DEG):
    """At rest with a fixed attitude (rad) for the whole run."""
    return Profile("stationary", {"heading": yaw, "alpha": pitch}, (), roll0=roll)


PROFILES = {"car": car, "aircraft": aircraft, "robot": robot, "cart": cart,
            "stationary": stationary}


def make_profile(name, duration) -> Profile:
    """The named profile (car, aircraft, robot, cart, stationary) covering duration (s)."""
    return PROFILES[name](duration)
