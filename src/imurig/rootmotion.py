"""Root motion from the legs: the character walks where the feet push it, on its floor.

Frames: ``W`` the rig's world (:attr:`Skeleton.frame`, its ``up``), ``J`` a joint; positions in
world units (the rig's own scale). The mapper gives local rotations ``q_PJ`` only; this module
gives the root's translation that goes with them.

1. **Feet on the target rig.** Forward kinematics of the mapped legs on the rig's own
   proportions (:meth:`Skeleton.positions` along the chains root -> feet only) gives, with the
   root at its rest offset, each contact point ``p_k(t)`` (K, 3) relative to a fixed root.
   The contact points are each foot's **heel** (the point of the floor under the ankle in the
   reference pose) and, where the rig has toes, its **ball** (the floor under the toes joint),
   carried by the foot bone. A toes joint is the rig maker's choice: where it sits nearer the
   heel than a human's ball does (:data:`BALL_MIN`, 15 % of the leg; CesiumMan's sits at the
   mid-foot, 8 %), the ball is put that far along the foot. A foot turning on its ball swings
   the body by the ball's distance from the ankle: on the short foot CesiumMan's hips swung
   7 cm more than the subject's in the walk's last turn (``docs/accuracy.md``). Each
   **knee** is a point too, the front of the knee (:data:`KNEE_RADIUS` ahead of the knee
   joint at the T-pose, carried by the shank): it is never the lowest while the person
   stands, walks or squats, and in a kneel it is what touches the floor.
2. **Floor.** The rig's rest floor: the lowest foot point (foot and toe joints and their end
   sites) of the reference T-pose the mapper refers to (:meth:`Skeleton.tpose_world`; the rest
   pose for a T-pose rig), so the character stands on it at the T-pose.
3. **Stance, per point, low and slow.** A point is *low* when it is within ``enter_height`` of
   the lowest point (relative heights do not need the root) and *slow* when its implied world
   speed (its motion relative to the root plus the root's recent velocity, smoothed over
   ``velocity_s``) is below ``enter_speed``; it enters contact when low and slow and leaves
   (hysteresis) when higher than ``exit_height`` above the lowest point or faster than
   ``exit_speed`` in the world. When no point qualifies, the slowest low one carries the body
   (a stop, a quick turn). Several points may be down at once (a flat foot, double support);
   a new contact's weight ramps in over ``blend_s`` and a lifted one stops counting at once
   (its motion is the swing's), so the root's position never jumps.
4. **Foot locking.** The horizontal root motion cancels the weighted mean horizontal motion of
   the contact points, ``Δroot = -Σ w_k Δp_k / Σ w_k``: a single planted point does not move
   in the world at all; two (double support) share the small disagreement their proportions
   make. A flat foot (heel and ball both down) counts by its pivot, the point between them
   that moves least (a foot turning on the floor turns about it, and the character's heel and
   ball are not the subject's); the root velocity the speeds refer to keeps the points' mean.
   Vertically the lowest point is put on the floor, so the character never sinks below it and
   a squat or a kneel lowers the hips.
5. **Flight.** Orientations alone cannot observe flight: a leg tucked in the air and a leg
   bent on the floor have the same rotations, and nothing in them says how high or how far the
   body flies. Two cues remain. Gravity: the ground pushes and never pulls, so when keeping the
   lowest point on the floor would make the rising body slow down faster than ``lift_off_g``
   times gravity (for a human-sized character, :data:`HUMAN_LEG_M`), the feet have left the
   ground. And sliding: no point qualifies for contact and even the slowest low one moves
   faster than ``flight_speed`` in the world. In flight the root keeps the horizontal velocity
   of the last stance (smoothed over ``flight_velocity_s``, at most ``max_flight_s``), so it
   does not drift, and it holds the take-off height, so it does not sink (tucked feet do not
   pull it down); legs reaching lower than at take-off lift it, so the feet never go below
   the floor. When it lands is the one thing the take-off tells: its vertical velocity under
   gravity gives the arc the body flies on, and the root lands when the feet come within
   ``landing_height`` of that arc on its way down (or reach it before), at the latest after
   ``max_flight_s`` (legs spread in the air never come back to the take-off height), and
   comes down onto the feet over ``blend_s``, never in one frame. A landing's absorbing bend
   is not a new take-off for ``settle_s``. ``flight="arc"`` also moves the
   root along that arc (the same landings; ``docs/accuracy.md``, "Flight"). A jump whose
   take-off shows neither cue is taken for a stance: its feet stay on the floor.

**Online (causal) API**, for the live path: :class:`RootMotion` ``(skeleton, *,
params=RootParams())``; :meth:`RootMotion.step` ``(local, times) -> RootStep`` takes one frame
``local`` (J, 4) with ``times`` a float, or a chunk (n, J, 4) with ``times`` (n,), and returns
the root translation (n, 3) for :attr:`Animation.root_translation` (the root joint's position
in its parent's coordinates), the displacement in W and the contact weights (n, K). It uses no
future frame: its added latency is :data:`LATENCY_FRAMES` = 0 frames. The offline path
(:func:`root_motion`) runs the same class over the whole take, so the two agree exactly.
A frame whose rotations or time are not finite moves nothing and is forgotten. Without
sensors on both thighs and shanks, :func:`legs_driven` says why and the root stays fixed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import frames as fr
from . import quat as Q
from .skeleton import Skeleton

#: Frames of look-ahead the online version needs (it needs none).
LATENCY_FRAMES = 0
#: The leg length (hip to floor, metres) of the human the gravity cue assumes.
HUMAN_LEG_M = 0.9
#: × leg length (hip to floor): the least horizontal distance of a foot's ball from its heel
#: (the CMU subjects' is 15.1 %, the Mixamo Soldier's 17 %, the X Bot's 11.6 %, Ready Player
#: Me's 13.8 %, CesiumMan's 8 %)
BALL_MIN = 0.15
#: × leg length: how far the front of the knee, which a kneel puts on the floor, is ahead of
#: the knee joint (a human knee is about 10 cm deep on a 0.9 m leg)
KNEE_RADIUS = 0.05
#: The bones whose sensors root motion needs (feet optional).
LEG_BONES = ("leftUpperLeg", "leftLowerLeg", "rightUpperLeg", "rightLowerLeg")
ROOT_MODES = ("legs", "fixed")
_SIDES = ("left", "right")


@dataclass(frozen=True)
class RootParams:
    """Thresholds of the stance detector, as fractions of the rig's leg length ``L`` (hip to
    floor) and seconds, so that they hold for a rig in metres or centimetres alike."""

    enter_height: float = 0.04   # × L above the lowest point: low enough to plant
    exit_height: float = 0.05    # × L: lifted, leaves contact
    enter_speed: float = 0.6     # × L per s: slow enough in the world to plant
    exit_speed: float = 0.9      # × L per s: sliding in the world, leaves
    flight_speed: float = 2.0    # × L per s: even the slowest low point slides: flight
    blend_s: float = 0.08        # a contact's weight ramps in or out over this
    max_flight_s: float = 0.5    # the last stance's velocity is held at most this long
    velocity_s: float = 0.05     # time constant of the root velocity the speeds refer to
    flight_velocity_s: float = 0.15  # and of the stance velocity a flight carries on
    max_speed: float = 8.0       # × L per s: the root velocity is never taken above this
    lift_off_g: float = 0.8      # × g: the body leaves the ground when asked to fall faster
    landing_height: float = 0.03  # × L: coming down, the feet land this far above the arc
    flight: str = "hold"         # the root's height in flight: "hold" the take-off height;
    #                              "arc" the take-off's velocity under gravity
    settle_s: float = 0.15       # after a landing the legs absorb it: no take-off this soon


@dataclass(frozen=True)
class FootGeometry:
    """Where a rig's feet touch its floor (module docstring, steps 1-2).

    ``joints`` (K,) the joint carrying each point (the foot's heel and ball, the shank's
    knee), ``offsets`` (K, 3) the point in that joint's frame, ``labels`` (K,) ``"left
    heel"``, ``"left ball"``..., the feet's points first, then ``"left knee"``, ``"right
    knee"``; ``side`` (K,) 0 left / 1 right, ``on_foot`` (K,) True for a heel or a ball,
    ``floor`` the floor's height along ``up`` (3,), ``leg_length`` hip to floor (world units),
    ``chain`` the joints (parents first) whose world pose the points need, ``root`` the root
    joint."""

    joints: np.ndarray
    offsets: np.ndarray
    labels: tuple[str, ...]
    side: np.ndarray
    on_foot: np.ndarray
    floor: float
    up: np.ndarray
    leg_length: float
    chain: np.ndarray
    root: int


def _subtree(sk: Skeleton, j: int) -> list[int]:
    out, stack = [], [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(sk.children(k))
    return out


def _ancestors(sk: Skeleton, j: int) -> list[int]:
    out = []
    while j >= 0:
        out.append(j)
        j = int(sk.parents[j])
    return out[::-1]


def foot_geometry(sk: Skeleton) -> FootGeometry | str:
    """The contact points and floor of ``sk`` in its reference T-pose, or why there are none
    (a sentence: a rig whose feet do not hang from its legs, or that has no legs)."""
    h = sk.humanoid
    need = [f"{s}{b}" for s in _SIDES for b in ("UpperLeg", "LowerLeg", "Foot")]
    lack = [b for b in need if b not in h]
    if lack:
        return "the rig has no " + ", ".join(lack)
    for s in _SIDES:
        if h[s + "LowerLeg"] not in _ancestors(sk, h[s + "Foot"]):
            return f"the rig's {s} foot does not hang from its {s} lower leg (an IK rig)"
    up = fr.get(sk.frame).up
    world = sk.tpose_world()
    pos = sk.positions(sk.tpose_local())
    low = []
    for s in _SIDES:
        for j in _subtree(sk, h[s + "Foot"]):
            low.append(pos[j] @ up)
            if j in sk.end_sites:
                low.append((pos[j] + Q.rotate(world[j], sk.end_sites[j])) @ up)
    floor = float(min(low))
    hip = np.mean([pos[h[s + "UpperLeg"]] @ up for s in _SIDES])
    leg = float(hip - floor)
    if not leg > 0:
        return "the rig's hips are not above its feet in its T-pose"
    joints, offsets, labels, side = [], [], [], []
    def under(p):  # the point of the floor under p
        return p - (p @ up - floor) * up

    for k, s in enumerate(_SIDES):
        f = h[s + "Foot"]
        heel = under(pos[f])
        places = [("heel", heel)]
        if s + "Toes" in h and h[s + "Toes"] in _subtree(sk, f):
            ball = under(pos[h[s + "Toes"]])
            d = float(np.linalg.norm(ball - heel))
            if 0 < d < BALL_MIN * leg:  # a toes joint short of where a human's ball is
                ball = heel + (ball - heel) * (BALL_MIN * leg / d)
            places.append(("ball", ball))
        for name, on_floor in places:
            joints.append(f)
            offsets.append(Q.rotate(Q.conj(world[f]), on_floor - pos[f]))
            labels.append(f"{s} {name}")
            side.append(k)
    on_foot = [True] * len(joints)
    for k, s in enumerate(_SIDES):  # the knees after the feet: the feet keep their places
        sh = h[s + "LowerLeg"]
        joints.append(sh)
        offsets.append(Q.rotate(Q.conj(world[sh]), KNEE_RADIUS * leg * sk.facing()))
        labels.append(f"{s} knee")
        side.append(k)
        on_foot.append(False)
    chain = sorted(set().union(*(_ancestors(sk, h[s + "Foot"]) for s in _SIDES)))
    roots = np.nonzero(sk.parents < 0)[0]
    root = int(_ancestors(sk, h["leftFoot"])[0])
    if root != int(roots[0]):
        return "the rig's legs hang from a second root joint, which the writers do not move"
    return FootGeometry(joints=np.array(joints), offsets=np.array(offsets), labels=tuple(labels),
                        side=np.array(side), on_foot=np.array(on_foot), floor=floor, up=up,
                        leg_length=leg, chain=np.array(chain), root=root)


def usable_geometry(sk: Skeleton) -> FootGeometry:
    """:func:`foot_geometry`, or ``ValueError`` with its reason when the rig has none (the
    steppers' constructors)."""
    geo = foot_geometry(sk)
    if isinstance(geo, str):
        raise ValueError(geo)
    return geo


def step_frames(local, times) -> tuple[np.ndarray, np.ndarray, bool]:
    """What a stepper's ``step`` takes, as a chunk: ``local`` (n, J, 4) and ``times`` (n,)
    from one frame (``local`` (J, 4), ``times`` a float: ``one`` True) or a chunk; a count
    that does not match is a ``ValueError``."""
    local = np.asarray(local, float)
    one = local.ndim == 2
    if one:
        local = local[None]
    t = np.atleast_1d(np.asarray(times, float))
    if t.shape != (local.shape[0],):
        raise ValueError(f"times {t.shape} do not match {local.shape[0]} frame(s)")
    return local, t, one


def chain_pose(sk: Skeleton, chain, local: np.ndarray, root_translation
               ) -> tuple[dict, dict]:
    """World rotations ``{j: q_WJ (..., 4)}`` and positions ``{j: (..., 3)}`` in W of the
    joints ``chain`` (each one's parent before it, from the root), as :meth:`Skeleton.fk` and
    :meth:`Skeleton.positions` compute them, for local rotations ``local`` (..., J, 4) and the
    root's translation ``root_translation`` ((3,) or (..., 3))."""
    local = np.asarray(local, float)
    world, pos = {}, {}
    for j in chain:
        p = int(sk.parents[j])
        if p < 0:
            world[j] = Q.mul(sk.root_parent, local[..., j, :])
            pos[j] = np.broadcast_to(sk.root_parent_position
                                     + Q.rotate(sk.root_parent, root_translation),
                                     local.shape[:-2] + (3,))
        else:
            world[j] = Q.mul(world[p], local[..., j, :])
            pos[j] = pos[p] + Q.rotate(world[p], sk.offsets[j])
    return world, pos


def contact_points(sk: Skeleton, geo: FootGeometry, local: np.ndarray) -> np.ndarray:
    """``p_k`` (..., K, 3) in W of the contact points for local rotations ``local``
    (..., J, 4), the root at its rest offset; forward kinematics along ``geo.chain`` only."""
    world, pos = chain_pose(sk, geo.chain.tolist(), local, sk.offsets[geo.root])
    return np.stack([pos[j] + Q.rotate(world[j], o)
                     for j, o in zip(geo.joints.tolist(), geo.offsets, strict=True)], axis=-2)


#: a foot is planted while one of its points carries this much contact weight
PLANTED = 0.5


def planted_feet(geo: FootGeometry, weights: np.ndarray) -> np.ndarray:
    """(n, 2) bool, left and right: a point of that foot (its heel or ball; a knee is no foot)
    carries at least :data:`PLANTED` of its contact weight (``weights`` (n, K) or (K,) of
    :class:`RootStep`): the contact the viewer rings and the live stream flags."""
    w = np.atleast_2d(weights)
    return np.stack([w[:, (geo.side == k) & geo.on_foot].max(axis=1) >= PLANTED
                     for k in range(2)], axis=1)


def legs_driven(driven_bones) -> str | None:
    """None when the sensors drive both thighs and shanks, else why root motion cannot be
    found from them."""
    lack = [b for b in LEG_BONES if b not in set(driven_bones)]
    if lack:
        return ("no sensor on " + ", ".join(lack) + ": root motion needs sensors on both "
                "thighs and shanks (feet optional)")
    return None


@dataclass(frozen=True)
class RootStep:
    """What :meth:`RootMotion.step` returns for n frames: ``root_translation`` (n, 3) the root
    joint's position in its parent's coordinates, ``displacement`` (n, 3) the character's
    translation in W from where it stood at the first frame, ``weights`` (n, K) each contact
    point's weight in [0, 1], ``flight`` (n,) True where no point was in contact."""

    root_translation: np.ndarray
    displacement: np.ndarray
    weights: np.ndarray
    flight: np.ndarray


@dataclass
class _State:
    t: float
    p: np.ndarray            # (K, 3) contact points relative to the fixed root
    disp: np.ndarray         # (3,) displacement in W
    down: np.ndarray         # (K,) bool in contact
    w: np.ndarray            # (K,) weights
    v: np.ndarray            # (3,) horizontal root velocity (W units / s)
    on_floor: float = 0.0    # the root height that put the lowest point on the floor
    vu: float = 0.0          # its rate of change, smoothed
    flying: bool = False
    flight_s: float = 0.0
    hold: float = 0.0        # the height at take-off
    vu_off: float = 0.0      # and the vertical velocity
    since_landing: float = np.inf  # seconds since the last landing
    above: float = 0.0       # after a landing, the height still to come down (eased)
    above_rate: float = 0.0  # and how fast it goes (over blend_s)
    v_slow: np.ndarray = field(default_factory=lambda: np.zeros(3))  # over flight_velocity_s


class RootMotion:
    """Causal root motion (module docstring, "Online API"): feed frames in time order with
    :meth:`step`; ``geometry`` is :func:`foot_geometry`'s (a :class:`FootGeometry`), or raises
    ``ValueError`` with the reason when the rig has none."""

    latency_frames = LATENCY_FRAMES

    def __init__(self, skeleton: Skeleton, *, params: RootParams | None = None):
        self.skeleton = skeleton
        self.geometry = geo = usable_geometry(skeleton)
        self.params = params or RootParams()
        self._state: _State | None = None
        self._q_root_parent_inv = Q.conj(skeleton.root_parent)
        self._rest_offset = skeleton.offsets[geo.root]

    def reset(self) -> None:
        """Start again: the next frame stands where the character stood at rest."""
        self._state = None

    def step(self, local, times) -> RootStep:
        """Root motion of one frame (``local`` (J, 4), ``times`` a float) or a chunk
        (``local`` (n, J, 4), ``times`` (n,)), following the frames already stepped."""
        local, t, one = step_frames(local, times)
        P = contact_points(self.skeleton, self.geometry, local)
        n, K = P.shape[0], P.shape[1]
        disp = np.empty((n, 3))
        w = np.empty((n, K))
        flight = np.zeros(n, bool)
        for i in range(n):
            disp[i], w[i], flight[i] = self._advance(P[i], float(t[i]))
        rt = self._rest_offset + Q.rotate(self._q_root_parent_inv, disp)
        return RootStep(root_translation=rt, displacement=disp, weights=w, flight=flight)

    def _pivot_motion(self, dp_h: np.ndarray, wt: np.ndarray) -> np.ndarray:
        """Each point's horizontal motion ``dp_h`` (K, 3), a flat planted foot's (heel and ball
        both down) replaced by the motion of its pivot: the point of the heel-ball line
        (between them) that moves least, where a foot turning on the floor turns (its motion
        is affine along the line)."""
        out = dp_h.copy()
        g = self.geometry
        for s in (0, 1):
            ks = np.nonzero((g.side == s) & g.on_foot)[0]
            if len(ks) != 2 or not (wt[ks] > 0).all():
                continue
            a, b = dp_h[ks[0]], dp_h[ks[1]]
            d = b - a
            dd = float(d @ d)
            lam = 0.0 if dd <= 0 else float(np.clip(-(a @ d) / dd, 0.0, 1.0))
            out[ks] = a + lam * d
        return out

    def _advance(self, p: np.ndarray, t: float):
        g, c = self.geometry, self.params
        up, L = g.up, g.leg_length
        h = p @ up
        lowest = float(h.min())
        e = h - lowest
        on_floor = g.floor - lowest  # the displacement along up that puts the lowest on it
        s = self._state
        if not (np.isfinite(t) and np.all(np.isfinite(p))):
            # a frame without usable rotations or time moves nothing and is forgotten
            if s is None:
                return np.zeros(3), np.zeros(len(p)), False
            return s.disp.copy(), s.w.copy(), s.flying
        if s is None:
            down = e < c.enter_height * L
            self._state = _State(t=t, p=p.copy(), disp=on_floor * up, down=down,
                                 w=down.astype(float), v=np.zeros(3), on_floor=on_floor)
            return self._state.disp.copy(), self._state.w.copy(), False
        dt = t - s.t
        dp = p - s.p
        dp_h = dp - np.outer(dp @ up, up)
        disp = s.disp.copy()
        height = float(disp @ up)
        if dt <= 0:  # a repeated or out-of-order time stamp: nothing moves
            s.p = p.copy()
            return disp, s.w.copy(), s.flying
        rate = dt / c.blend_s if c.blend_s > 0 else 1.0
        # the root's vertical velocity if the lowest point stays on the floor, and the
        # acceleration that asks of the body: the ground pushes, it never pulls, so a body
        # slowing its rise faster than gravity would has left the ground
        vu = (on_floor - s.on_floor) / dt
        acc = (vu - s.vu) / max(c.velocity_s, dt)
        gravity = 9.81 * L / HUMAN_LEG_M  # in the rig's units, as if it were human-sized
        speed = np.linalg.norm(dp_h / dt + s.v, axis=-1)  # implied world speed of each point
        if not s.flying:
            s.since_landing += dt
            down = s.down & ~((e > c.exit_height * L) | (speed > c.exit_speed * L))
            down |= (e < c.enter_height * L) & (speed < c.enter_speed * L)
            if not down.any():
                # no point qualifies: the slowest low one carries the body unless even it
                # moves faster than flight_speed in the world (the feet fly apart, or move
                # against the velocity the body had)
                k = int(np.argmin(np.where(e < c.enter_height * L, speed, np.inf)))
                down[k] = speed[k] < c.flight_speed * L
            settled = s.since_landing >= c.settle_s
            if not down.any() or (settled and s.vu > 0 and acc < -c.lift_off_g * gravity):
                s.flying, s.flight_s, s.hold, s.vu_off = True, 0.0, height, max(s.vu, 0.0)
        if s.flying:
            s.flight_s += dt
            down = np.zeros_like(s.down)
            wt = np.zeros_like(s.w)
            v = s.v if s.flight_s <= c.max_flight_s else np.zeros(3)
            d_h = (s.v_slow if s.flight_s <= c.max_flight_s else np.zeros(3)) * dt
            # when the body comes down: the take-off's vertical velocity under gravity, never
            # below the take-off height (a body in the air does not sink below where it left
            # the ground; tucked feet would otherwise pull it down and land it on them)
            arc = s.hold + max(0.0, s.vu_off * s.flight_s - 0.5 * gravity * s.flight_s ** 2)
            falling = s.flight_s * gravity > s.vu_off
            # the root holds the take-off height ("hold"), or rises and falls on the arc;
            # either way it lands when the arc says the feet reach the floor
            new_h = max(arc if c.flight == "arc" else s.hold, on_floor)
            # the feet reach the floor (coming down, within landing_height: the arc is only an
            # estimate of the body's); at the latest after max_flight_s (legs spread in the air
            # never come back down to the take-off height: the body comes down onto them)
            if (on_floor >= arc - (c.landing_height * L if falling else 0.0)
                    or s.flight_s > c.max_flight_s):
                s.flying, s.since_landing = False, 0.0
                down = e < c.enter_height * L
                wt = down * rate
                # the body comes down onto the feet over blend_s, not in one frame (a take-off
                # that lands in its own frame was no flight: nothing to come down from)
                s.above = new_h - on_floor if s.flight_s > dt else 0.0
                s.above_rate = s.above / c.blend_s if c.blend_s > 0 else np.inf
                new_h = on_floor + s.above
        else:
            # a point ramps in over blend_s; a lifted one stops counting at once (its motion
            # is the swing's, which must not drag the body)
            wt = np.where(down, np.clip(np.where(s.down, s.w, 0.0) + rate, 0.0, 1.0), 0.0)
            d_mean = -(wt @ dp_h) / wt.sum()
            d_h = -(wt @ self._pivot_motion(dp_h, wt)) / wt.sum()
            v = s.v + (d_mean / dt - s.v) * min(1.0, dt / c.velocity_s)
            # the push-off's velocity over its last flight_velocity_s: the peak of the last
            # few frames (velocity_s) carried the playground's jumps 36-66 % too far
            s.v_slow = s.v_slow + (d_h / dt - s.v_slow) * min(1.0, dt / c.flight_velocity_s)
            top = c.max_speed * L
            v = v if np.linalg.norm(v) <= top else v * (top / np.linalg.norm(v))
            s.above = max(0.0, s.above - s.above_rate * dt)
            new_h = on_floor + s.above
        disp += d_h + (new_h - height) * up
        s.vu += (vu - s.vu) * min(1.0, dt / c.velocity_s)
        s.t, s.p, s.disp, s.down, s.w, s.v, s.on_floor = t, p.copy(), disp, down, wt, v, on_floor
        return disp.copy(), wt.copy(), s.flying

@dataclass(frozen=True)
class RootReport:
    """What root motion did (``Animation.report.root_motion``): ``mode`` ``"legs"`` or
    ``"fixed"``, ``why`` the reason when fixed, ``points`` the contact points, per point
    ``stances`` (how many times it was planted), ``stride_length`` (the median distance between
    a heel's successive plants, world units) and ``distance`` travelled by the hips
    horizontally, ``flight_frames`` frames without contact, ``floor`` the floor height,
    ``foot_lock`` what foot locking by the legs did (:class:`imurig.footlock.LockReport`,
    ``--root legs`` only), ``flight`` the height in flight (:attr:`RootParams.flight`)."""

    mode: str = "fixed"
    why: str | None = None
    points: tuple[str, ...] = ()
    stances: dict = field(default_factory=dict)
    stride_length: float | None = None
    distance: float | None = None
    flight_frames: int = 0
    floor: float | None = None
    foot_lock: object | None = None
    flight: str = "hold"

    def lines(self) -> list[str]:
        if self.mode != "legs":
            return [f"root fixed at its rest position: {self.why}"] if self.why else \
                ["root fixed at its rest position (--root fixed)"]
        out = [f"root motion from the legs: {self.distance:.3g} rig units travelled, "
               + ", ".join(f"{k} {v} stances" for k, v in self.stances.items()
                           if v or not k.endswith("knee"))]  # a knee only when knelt on
        if self.stride_length is not None:
            out.append(f"stride length {self.stride_length:.3g} (median distance between a "
                       "heel's plants)")
        if self.flight_frames:
            height = ("the take-off height held" if self.flight == "hold" else
                      "the take-off's arc under gravity, never below the take-off height")
            out.append(f"{self.flight_frames} frames in flight: the last stance's horizontal "
                       f"velocity and {height} (orientations do not observe flight)")
        if self.foot_lock is not None:
            out.extend(self.foot_lock.lines())
        return out

    def as_dict(self) -> dict:
        return {"mode": self.mode, "why": self.why, "points": list(self.points),
                "stances": dict(self.stances), "stride_length": self.stride_length,
                "distance": self.distance, "flight_frames": self.flight_frames,
                "floor": self.floor, "flight": self.flight,
                "foot_lock": None if self.foot_lock is None else self.foot_lock.as_dict()}


def stances(weights: np.ndarray) -> list[tuple[int, int]]:
    """Runs ``(first, last + 1)`` of frames where a weight (n,) is positive."""
    on = np.concatenate(([False], np.asarray(weights) > 0, [False]))
    d = np.diff(on.astype(int))
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(),
                    strict=True))


def root_motion(sk: Skeleton, local: np.ndarray, times: np.ndarray, *,
                params: RootParams | None = None, chunk: int = 1 << 14
                ) -> tuple[np.ndarray, RootReport, RootStep | None]:
    """Root translation (N, 3) for the whole take ``local`` (N, J, 4) at ``times`` (N,), its
    :class:`RootReport` and the per-frame :class:`RootStep` (:class:`RootMotion` run over the
    frames in chunks). A rig without usable feet gives the rest offset and the reason."""
    try:
        rm = RootMotion(sk, params=params)
    except ValueError as e:
        roots = np.nonzero(sk.parents < 0)[0]
        return (np.tile(sk.offsets[roots[0]], (len(times), 1)),
                RootReport(mode="fixed", why=str(e)), None)
    parts = [rm.step(local[a:a + chunk], times[a:a + chunk])
             for a in range(0, len(times), chunk)]
    res = RootStep(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("root_translation", "displacement", "weights", "flight")))
    geo = rm.geometry
    up = geo.up
    counts, plants = {}, {}
    for k, label in enumerate(geo.labels):
        runs = stances(res.weights[:, k])
        counts[label] = len(runs)
        if label.endswith("heel") and runs:
            first = [a for a, _ in runs]
            plants[label] = contact_points(sk, geo, local[first])[:, k] \
                + res.displacement[first]
    strides = []
    for pts in plants.values():
        if len(pts) > 1:
            d = np.diff(pts, axis=0)
            d = d - np.outer(d @ up, up)
            strides.extend(np.linalg.norm(d, axis=-1).tolist())
    dh = np.diff(res.displacement, axis=0)
    dh = dh - np.outer(dh @ up, up)
    report = RootReport(mode="legs", points=geo.labels, stances=counts,
                        stride_length=float(np.median(strides)) if strides else None,
                        distance=float(np.linalg.norm(dh, axis=-1).sum()),
                        flight_frames=int(res.flight.sum()), floor=geo.floor,
                        flight=rm.params.flight)
    return res.root_translation, report, res
