"""Reference trajectories for simulated flights, vectorised over flights.

Every generator returns position, velocity and acceleration references of shape (F, S, 3) on a common
time axis ``t`` (S,), for F flights drawn from ``rng``. The shapes follow the VECTOR paper:

- circle:   p(t) = c + r (cos(w t) v1 + sin(w t) v2)
- infinity: p(t) = c + r (cos(w t) v1 + sin(2 w t) v2)    (a lemniscate-like figure eight)

with the centre's x, y in [-40, 40] m and z in [5, 20] m, a random plane normal (v1, v2 spanning the
plane), r in [1, 5] m and w in [0.3, 1.0] rad/s. ``lines`` flies straight legs between random
waypoints with trapezoidal speed profiles (accelerate, cruise, decelerate, stop); ``tours`` flies a
smooth curve through random waypoints at up to ~10 m/s (cruise speeds log-uniform, so slow flights are
as common as fast ones); ``hovers`` is a tour at walking pace within a few metres (station keeping,
inspection); ``sweeps`` are excitation manoeuvres as flown for system identification, dead-reckoning
datasets and survey zig-zags: a slow tour with an oscillation of 0.2-0.8 Hz along one axis (vertical, or
a horizontal direction), between sinusoidal and triangular in shape, switched on and off in bouts;
``cruises`` fly long straight legs (60-400 m) at steady speeds of 3-20 m/s (transit and survey flight);
``races`` fly laps of a closed gate course (5-8 gates within 6-25 m of its centre) at 3-14 m/s;
``sticks`` are flown by hand in velocity mode (as PX4's position mode or a DJI's sticks): the pilot
holds random velocity commands for a few tenths of a second to a few seconds and the vehicle chases
each one with a first-order response saturated at its acceleration limit, so manoeuvres start and end
abruptly, unlike the smooth curves above; ``agiles`` are circles and figure-eights flown fast, at the
rate that gives each a peak acceleration of 3-15 m/s^2 (the shapes above reach at most 5 and 20 m/s^2,
most far less); ``dashes`` are smooth 3-D curves through random waypoints 1-5 m apart (as tours), flown at
the pace that gives each spline a peak acceleration of 10-40 m/s^2 (at most 15 m/s), as racing lines are.
The spline is drawn until it outlasts the flight, so its sharpest turn may lie beyond the flight's end and
the flight itself peak lower (an eighth of 60 s flights at 100 Hz below 10 m/s^2, the lowest 2.9 m/s^2): the
shipped model was trained on these flights, so the draw stays as it is (its command reproduces it).
``tights`` are sustained tight turns as racing drones fly them: circles and figure-eights of 1-5 m radius in
planes within 30 degrees of level, at the rate that gives a peak acceleration of 10-30 m/s^2 (1-3 g, a third
of a circle or more in a second), which the agile shapes never reach; the point mass flies them with a racer's
thrust and tilt (:func:`~hybridtraj.synth.vehicle.racer_params`), as no camera drone could. ``turns`` are the
same up to 2 g (10-20 m/s^2).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from .._validation import FloatArray

__all__ = [
    "circles",
    "infinities",
    "lines",
    "tours",
    "hovers",
    "sweeps",
    "races",
    "sticks",
    "agiles",
    "dashes",
    "cruises",
    "tights",
    "turns",
    "Reference",
]

Reference = tuple[FloatArray, FloatArray, FloatArray]


def _centres(rng: np.random.Generator, F: int) -> FloatArray:
    return np.column_stack([rng.uniform(-40, 40, F), rng.uniform(-40, 40, F), rng.uniform(5, 20, F)])


def _planes(rng: np.random.Generator, F: int) -> tuple[FloatArray, FloatArray]:
    """Orthonormal in-plane axes (v1, v2) of random planes (random unit normals)."""
    nrm = rng.normal(size=(F, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    helper = np.where(np.abs(nrm[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    v1 = np.cross(nrm, helper)
    v1 /= np.linalg.norm(v1, axis=1, keepdims=True)
    v2 = np.cross(nrm, v1)
    return v1, v2


def _level_planes(rng: np.random.Generator, F: int, max_tilt: float) -> tuple[FloatArray, FloatArray]:
    """Orthonormal in-plane axes (v1, v2) of planes tilted from level by up to ``max_tilt`` (rad), their
    normals' azimuths uniform and the tilt's cosine uniform (normals uniform on that cap of the sphere)."""
    cz = rng.uniform(np.cos(max_tilt), 1.0, F)
    az = rng.uniform(0.0, 2.0 * np.pi, F)
    sz = np.sqrt(1.0 - cz**2)
    nrm = np.column_stack([sz * np.cos(az), sz * np.sin(az), cz])
    v1 = np.cross(nrm, np.array([[1.0, 0.0, 0.0]]))  # the normal is within 30-90 degrees of z: never along x
    v1 /= np.linalg.norm(v1, axis=1, keepdims=True)
    return v1, np.cross(nrm, v1)


def _periodic(
    t: FloatArray,
    rng: np.random.Generator,
    F: int,
    k2: FloatArray | float,
    peak: FloatArray | None = None,
    max_tilt: float | None = None,
) -> Reference:
    """Circles (k2 = 1) or figure-eights (k2 = 2) at rates uniform in 0.3-1 rad/s, or, given ``peak``
    (F,), at the rate that gives that peak acceleration (m/s^2): r w^2 k2^2; in random planes, or given
    ``max_tilt`` (rad), in planes tilted from level by at most that."""
    c = _centres(rng, F)
    v1, v2 = _planes(rng, F) if max_tilt is None else _level_planes(rng, F, max_tilt)
    r = rng.uniform(1.0, 5.0, F)[:, None, None]
    rate = rng.uniform(0.3, 1.0, F) if peak is None else np.sqrt(peak / (r[:, 0, 0] * np.asarray(k2) ** 2))
    w = rate[:, None, None]
    k2 = np.broadcast_to(np.asarray(k2, dtype=np.float64), (F,))[:, None, None]
    phase = rng.uniform(0, 2 * np.pi, F)[:, None, None]
    s = w * t[None, :, None] + phase  # (F, S, 1)
    a1, a2 = v1[:, None, :], v2[:, None, :]
    pos = c[:, None, :] + r * (np.cos(s) * a1 + np.sin(k2 * s) * a2)
    vel = r * w * (-np.sin(s) * a1 + k2 * np.cos(k2 * s) * a2)
    acc = -r * w**2 * (np.cos(s) * a1 + k2**2 * np.sin(k2 * s) * a2)
    return pos, vel, acc


def circles(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Circles in random planes (see module docstring)."""
    return _periodic(t, rng, F, 1.0)


def infinities(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Figure-eight shapes in random planes (sin(2wt) on the second axis)."""
    return _periodic(t, rng, F, 2.0)


def agiles(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Agile circles and figure-eights (half each): the shapes above flown at rates that give a peak
    acceleration log-uniform in 3-15 m/s^2 (r w^2 for a circle, 4 r w^2 for a figure-eight)."""
    k2 = np.where(rng.random(F) < 0.5, 1.0, 2.0)
    peak = np.exp(rng.uniform(np.log(3.0), np.log(15.0), F))
    return _periodic(t, rng, F, k2, peak)


def tights(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Sustained tight turns: circles and figure-eights (half each) of 1-5 m radius, in planes within 30
    degrees of level, flown at rates that give a peak acceleration log-uniform in 10-30 m/s^2."""
    return _sustained_turns(t, rng, F, 10.0, 30.0)


def turns(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """The tight turns up to 2 g: as :func:`tights`, at a peak acceleration log-uniform in 10-20 m/s^2."""
    return _sustained_turns(t, rng, F, 10.0, 20.0)


def _sustained_turns(t: FloatArray, rng: np.random.Generator, F: int, lo: float, hi: float) -> Reference:
    """The tight turns at a peak acceleration log-uniform in ``lo``-``hi`` (m/s^2), drawn in one order for both."""
    k2 = np.where(rng.random(F) < 0.5, 1.0, 2.0)
    peak = np.exp(rng.uniform(np.log(lo), np.log(hi), F))
    return _periodic(t, rng, F, k2, peak, max_tilt=np.deg2rad(30.0))


def lines(t: FloatArray, rng: np.random.Generator, F: int, max_speed: float = 10.0) -> Reference:
    """Straight legs between random waypoints, each with accelerate / cruise / decelerate / hover."""
    return _legs(t, rng, F, (5.0, 40.0), (0.3, max_speed), (0.5, 8.0), (0.0, 3.0))


def cruises(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Long straight legs (60-400 m) at a steady cruise speed log-uniform in 3-20 m/s, the speed changed at
    0.5-4 m/s^2 at each end, a pause of up to 1 s between legs: transit and survey flight, where the speed
    holds for tens of seconds (the lines above reach 10 m/s for a few seconds at most)."""
    return _legs(t, rng, F, (60.0, 400.0), (3.0, 20.0), (0.5, 4.0), (0.0, 1.0))


def _legs(
    t: FloatArray,
    rng: np.random.Generator,
    F: int,
    length: tuple[float, float],
    speed: tuple[float, float],
    accel: tuple[float, float],
    pause: tuple[float, float],
) -> Reference:
    """Straight legs between random waypoints, each of a length uniform in ``length`` (m), a peak speed
    log-uniform in ``speed`` (m/s), reached and left at an acceleration uniform in ``accel`` (m/s^2; a
    triangular profile where the leg is too short), then a hover uniform in ``pause`` (s)."""
    S = t.shape[0]
    pos = np.empty((F, S, 3))
    vel = np.zeros((F, S, 3))
    acc = np.zeros((F, S, 3))
    T = t[-1] - t[0]
    for f in range(F):
        p0 = _centres(rng, 1)[0]
        tt = t[0]
        segs: list[tuple[float, float, float, float, FloatArray, FloatArray]] = []
        while tt < t[0] + T:
            d = rng.normal(size=3)
            d[2] *= 0.3
            d /= np.linalg.norm(d)
            L = rng.uniform(*length)
            vmax = float(np.exp(rng.uniform(np.log(speed[0]), np.log(speed[1]))))
            amax = rng.uniform(*accel)
            ta = vmax / amax
            if amax * ta * ta > L:  # triangular profile
                ta = np.sqrt(L / amax)
                vmax = amax * ta
            tc = (L - amax * ta * ta) / vmax
            hover = rng.uniform(*pause)
            segs.append((tt, ta, tc, amax, p0.copy(), d))
            p0 = p0 + L * d
            tt += 2 * ta + tc + hover
        for t0, ta, tc, am, ps, d in segs:
            m = t >= t0
            u = t[m] - t0
            vpk = am * ta
            s_ = np.where(
                u < ta,
                0.5 * am * u**2,
                np.where(
                    u < ta + tc,
                    0.5 * am * ta**2 + vpk * (u - ta),
                    np.where(
                        u < 2 * ta + tc,
                        0.5 * am * ta**2 + vpk * tc + vpk * (u - ta - tc) - 0.5 * am * (u - ta - tc) ** 2,
                        am * ta**2 + vpk * tc,
                    ),
                ),
            )
            sd = np.where(
                u < ta, am * u, np.where(u < ta + tc, vpk, np.where(u < 2 * ta + tc, vpk - am * (u - ta - tc), 0.0))
            )
            sdd = np.where(u < ta, am, np.where(u < ta + tc, 0.0, np.where(u < 2 * ta + tc, -am, 0.0)))
            pos[f, m] = ps + s_[:, None] * d
            vel[f, m] = sd[:, None] * d
            acc[f, m] = sdd[:, None] * d
    return pos, vel, acc


def tours(
    t: FloatArray,
    rng: np.random.Generator,
    F: int,
    max_speed: float = 10.0,
    min_speed: float = 0.3,
    spread_range: tuple[float, float] = (3.0, 15.0),
) -> Reference:
    """Smooth curves (cubic splines) through random waypoints, timed for a log-uniform cruise speed."""
    S = t.shape[0]
    pos = np.empty((F, S, 3))
    vel = np.empty((F, S, 3))
    acc = np.empty((F, S, 3))
    for f in range(F):
        speed = float(np.exp(rng.uniform(np.log(min_speed), np.log(max_speed))))
        spread = rng.uniform(*spread_range)
        pts = [_centres(rng, 1)[0]]
        times = [t[0]]
        while times[-1] <= t[-1] + 2.0:
            step = rng.normal(size=3) * np.array([spread, spread, 0.25 * spread])
            pts.append(pts[-1] + step)
            # a cubic through unevenly spaced points overshoots the mean speed: leave margin
            times.append(times[-1] + max(1.6 * np.linalg.norm(step) / speed, 1.0))
        cs = CubicSpline(np.array(times), np.array(pts), bc_type="clamped")
        pos[f], vel[f], acc[f] = cs(t), cs(t, 1), cs(t, 2)
    return pos, vel, acc


def dashes(
    t: FloatArray,
    rng: np.random.Generator,
    F: int,
    peak_range: tuple[float, float] = (10.0, 40.0),
    spread_range: tuple[float, float] = (1.0, 5.0),
    max_speed: float = 15.0,
) -> Reference:
    """Racing lines: a cubic spline through random waypoints (steps of ``spread`` m, a third of it
    vertically), time-scaled so that its peak acceleration is log-uniform in ``peak_range`` (m/s^2), or
    slower where that would pass ``max_speed``. With p(t) = P(k t): v = k P', a = k^2 P''."""
    S = t.shape[0]
    pos = np.empty((F, S, 3))
    vel = np.empty((F, S, 3))
    acc = np.empty((F, S, 3))
    T = t[-1] - t[0]
    for f in range(F):
        peak = float(np.exp(rng.uniform(*np.log(peak_range))))
        spread = rng.uniform(*spread_range)
        pts, knots = [_centres(rng, 1)[0]], [0.0]
        while True:
            for _ in range(8):  # knots spaced by 1.6x the step's length (unit nominal speed)
                step = rng.normal(size=3) * np.array([spread, spread, 0.3 * spread])
                pts.append(pts[-1] + step)
                knots.append(knots[-1] + max(1.6 * float(np.linalg.norm(step)), 0.5))
            cs = CubicSpline(np.array(knots), np.array(pts), bc_type="clamped")
            u = np.linspace(0.0, knots[-1], 40 * len(knots))
            k = min(
                np.sqrt(peak / np.max(np.linalg.norm(cs(u, 2), axis=1))),
                max_speed / np.max(np.linalg.norm(cs(u, 1), axis=1)),
            )
            if k * T + 1.0 <= knots[-1]:  # the curve outlasts the flight
                break
        s = k * (t - t[0])
        pos[f], vel[f], acc[f] = cs(s), k * cs(s, 1), k * k * cs(s, 2)
    return pos, vel, acc


def hovers(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Station keeping with slow wandering: tours at 0.05-0.8 m/s within 0.3-3 m."""
    return tours(t, rng, F, max_speed=0.8, min_speed=0.05, spread_range=(0.3, 3.0))


def sweeps(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Excitation manoeuvres: a slow tour (0.2-4 m/s) plus an oscillation along one axis.

    The axis is vertical for a third of the flights and a random horizontal direction otherwise; the
    frequency is 0.2-0.8 Hz, the amplitude ``A`` at most 3 m with ``A w^2`` (the peak acceleration of the
    fundamental) 1-8 m/s^2, and the wave ``A (sin(phi) + b sin(3 phi))`` with ``b`` in [-1/9, 1/9] runs from
    rounded (b > 0) through sinusoidal to triangular (b = -1/9: a zig-zag; its turns take up to twice the
    fundamental's acceleration). The oscillation is switched on and off in bouts of 4-20 s with 1 s
    raised-cosine ramps. Velocity and acceleration of the sum are exact: the base tour's from its spline,
    the oscillation's in closed form, the ramps included.
    """
    pos, vel, acc = tours(t, rng, F, max_speed=4.0, min_speed=0.2)
    S = t.shape[0]
    for f in range(F):
        if rng.random() < 1 / 3:
            axis = np.array([0.0, 0.0, 1.0])
        else:
            a = rng.uniform(0, 2 * np.pi)
            axis = np.array([np.cos(a), np.sin(a), 0.0])
        w = 2 * np.pi * rng.uniform(0.2, 0.8)
        amp = min(3.0, rng.uniform(1.0, 8.0) / w**2)
        b = rng.uniform(-1 / 9, 1 / 9)
        phi = w * (t - t[0]) + rng.uniform(0, 2 * np.pi)
        y = amp * (np.sin(phi) + b * np.sin(3 * phi))
        yd = amp * w * (np.cos(phi) + 3 * b * np.cos(3 * phi))
        ydd = -amp * w**2 * (np.sin(phi) + 9 * b * np.sin(3 * phi))
        # envelope: bouts on and off, 1 s raised-cosine ramps between them
        e, ed, edd = np.zeros(S), np.zeros(S), np.zeros(S)
        tt, on = t[0] - rng.uniform(0, 10), bool(rng.random() < 0.7)
        ramp = 1.0
        while tt < t[-1]:
            length = rng.uniform(4.0, 20.0)
            if on:
                u = t - tt
                m = (u >= 0) & (u < length)
                up = np.clip(u / ramp, 0, 1)
                down = np.clip((length - u) / ramp, 0, 1)
                r = np.minimum(up, down)
                rising = up <= down
                s_ = np.where(rising, up, down)
                sgn = np.where(rising, 1.0, -1.0)
                inside = (r > 0) & (r < 1)
                g = 0.5 - 0.5 * np.cos(np.pi * s_)
                gd = np.where(inside, sgn * 0.5 * np.pi / ramp * np.sin(np.pi * s_), 0.0)
                gdd = np.where(inside, 0.5 * (np.pi / ramp) ** 2 * np.cos(np.pi * s_), 0.0)
                e[m], ed[m], edd[m] = g[m], gd[m], gdd[m]
            tt += length
            on = not on
        osc = e * y
        osc_d = ed * y + e * yd
        osc_dd = edd * y + 2 * ed * yd + e * ydd
        pos[f] += osc[:, None] * axis
        vel[f] += osc_d[:, None] * axis
        acc[f] += osc_dd[:, None] * axis
    return pos, vel, acc


def races(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Laps of a drone-racing course: a closed, periodic cubic spline through 5-8 gates.

    The gates sit at increasing angles around the course's centre (even spacing, jittered by up to a
    third of it), 6-25 m from it and 1-6 m above it; the legs between gates are timed for a cruise speed
    log-uniform in 3-14 m/s (the spline's speed then varies along the lap), and the whole lap slowed
    where needed so that its peak acceleration stays within the flight's limit, 4-10 m/s^2 (a vehicle
    of little tilt may still fall behind on a tight course, and then chase it at its limits); the
    flight starts at a random point of a lap. Each flight gets its own course. Position, velocity and
    acceleration come from the spline, continuous across laps.
    """
    pos = np.empty((F, t.shape[0], 3))
    vel = np.empty_like(pos)
    acc = np.empty_like(pos)
    for f in range(F):
        n = int(rng.integers(5, 9))
        base = 2 * np.pi * np.arange(n) / n
        ang = base + rng.uniform(-1 / 3, 1 / 3, n) * (2 * np.pi / n) + rng.uniform(0, 2 * np.pi)
        rad = rng.uniform(6.0, 25.0, n)
        centre = _centres(rng, 1)[0]
        gates = np.column_stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(1.0, 6.0, n)]) + centre
        if rng.random() < 0.5:  # either way round
            gates = gates[::-1]
        loop = np.vstack([gates, gates[:1]])
        speed = float(np.exp(rng.uniform(np.log(3.0), np.log(14.0))))
        legs = np.linalg.norm(np.diff(loop, axis=0), axis=1)
        knots = np.concatenate([[0.0], np.cumsum(np.maximum(legs / speed, 0.3))])
        cs = CubicSpline(knots, loop, bc_type="periodic")
        # slower where the course asks more than 4-10 m/s^2: acceleration goes as 1 / time^2
        a_lim = rng.uniform(4.0, 10.0)
        peak = float(np.linalg.norm(cs(np.linspace(0, knots[-1], 400), 2), axis=1).max())
        if peak > a_lim:
            knots = knots * np.sqrt(peak / a_lim)
            cs = CubicSpline(knots, loop, bc_type="periodic")
        u = (t - t[0] + rng.uniform(0, knots[-1])) % knots[-1]
        pos[f], vel[f], acc[f] = cs(u), cs(u, 1), cs(u, 2)
    return pos, vel, acc


def sticks(t: FloatArray, rng: np.random.Generator, F: int) -> Reference:
    """Velocity-mode stick flying (see module docstring).

    Per flight: a speed limit log-uniform in 0.5-12 m/s, an acceleration limit log-uniform in
    1.5-12 m/s^2, a response time of 0.3-1.5 s. The pilot's commands are held for a log-uniform 0.3-3 s
    each: a random horizontal direction at a speed uniform up to the limit (a fifth of the holds are a
    stop), and a vertical speed of up to a third of it; a command given more than 30 m (horizontally)
    from the flight's start points back towards it, one given below 4 m or above 25 m of height climbs
    or descends. The reference's acceleration is the saturated first-order law
    ``a = clip((v_cmd - v) / tau)`` (norm at most the limit), its velocity and position the law's exact
    integrals over each sample step (held acceleration: the reference stays consistent to rounding).
    """
    S = t.shape[0]
    dt = np.diff(t, prepend=t[0])
    v_max = np.exp(rng.uniform(np.log(0.5), np.log(12.0), F))
    a_max = np.exp(rng.uniform(np.log(1.5), np.log(12.0), F))
    tau = rng.uniform(0.3, 1.5, F)
    start = _centres(rng, F)
    start[:, 2] = rng.uniform(4.0, 25.0, F)
    pos = np.empty((F, S, 3))
    vel = np.empty_like(pos)
    acc = np.empty_like(pos)
    p = start.copy()
    v = np.zeros((F, 3))
    cmd = np.zeros((F, 3))
    until = np.full(F, -np.inf)
    for k in range(S):
        due = t[k] >= until  # new commands (given where the flight was a sample ago)
        if due.any():
            n = int(due.sum())
            ang = rng.uniform(0, 2 * np.pi, n)
            speed = rng.uniform(0.0, 1.0, n) * v_max[due] * (rng.random(n) >= 0.2)
            c = np.column_stack([np.cos(ang) * speed, np.sin(ang) * speed, rng.uniform(-1 / 3, 1 / 3, n) * speed])
            off = p[due, :2] - start[due, :2]
            dist = np.hypot(off[:, 0], off[:, 1])
            out = dist > 30.0
            c[out, :2] = -np.hypot(c[out, 0], c[out, 1])[:, None] * off[out] / dist[out, None]
            z = p[due, 2]
            c[:, 2] = np.where(z < 4.0, np.abs(c[:, 2]), np.where(z > 25.0, -np.abs(c[:, 2]), c[:, 2]))
            cmd[due] = c
            until[due] = t[k] + np.exp(rng.uniform(np.log(0.3), np.log(3.0), n))
        if k > 0:  # the acceleration of the step before, held over it
            h = dt[k]
            p = p + v * h + 0.5 * acc[:, k - 1] * h * h
            v = v + acc[:, k - 1] * h
        a = (cmd - v) / tau[:, None]
        a *= np.minimum(1.0, a_max / np.maximum(np.linalg.norm(a, axis=1), 1e-12))[:, None]
        pos[:, k], vel[:, k], acc[:, k] = p, v, a
    return pos, vel, acc
