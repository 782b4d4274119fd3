"""Closed race tracks made of straights and circular arcs, and range finders on them.

A track is a centreline of ``S`` segments, each a straight (curvature 0) or an arc of
constant signed curvature ``kappa`` (> 0 turns left, counter-clockwise), of constant
width. Its borders are the centreline offset by ``+-width/2``: offsets of lines are
lines and offsets of arcs are concentric arcs, so every border piece is a line segment
or an arc and a ray meets it in closed form (:func:`cast_rays`): no ray marching.

The geometry is built once on the host in float64 NumPy (:func:`build`) and stored as a
small :class:`Track` pytree of float32 arrays that the env functions take as an
argument (it jits and could be vmapped over tracks of the same segment count).

Coordinates: ``x, y`` in metres, heading ``psi`` in radians from the x axis,
counter-clockwise; the left normal of heading ``psi`` is ``(-sin psi, cos psi)``; a
lateral offset ``n > 0`` is to the left of the centreline (TORCS' ``trackPos > 0``).
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

# A segment is ("straight", length_m) or ("arc", radius_m, turn_deg): turn_deg > 0 is a
# left turn. CG-Speedway-like: a fast oval-ish speedway with a kink and two sweeping
# hairpins; built as a half-lap turning 180 degrees, repeated (a half-lap repeated after
# a 180-degree rotation returns to its start, so the lap closes by construction).
SPEEDWAY_HALF: tuple[tuple, ...] = (
    ("straight", 330.0),
    ("arc", 150.0, 70.0),
    ("straight", 120.0),
    ("arc", 250.0, -25.0),
    ("arc", 120.0, 135.0),
)
SPEEDWAY_WIDTH = 15.0  # m, CG Speedway number 1 is 15 m wide
# A short circuit for CPU budgets (about 654 m, 15 m wide): a 20 m straight, a sweeping
# 70-degree left arc of radius 110 m and a 110-degree left arc of radius 90 m, repeated.
# The reference PID prior laps it in about 27.5 s from rest (the speedway takes 77 s),
# so episodes of about 30 s time a lap. Its radii are the tightest the prior survives
# with a margin: it holds about 100 km/h without braking, and on an oval of radius 80 m
# it weaves off the track in the second curve; at 85-90 m it laps.
SHORT_HALF: tuple[tuple, ...] = (
    ("straight", 20.0),
    ("arc", 110.0, 70.0),
    ("arc", 90.0, 110.0),
)
# TORCS tracks read from the user's TORCS data (never shipped here): name -> path in it
TORCS_TRACKS = {"g-track-1": "tracks/road/g-track-1/g-track-1.xml"}
# where TORCS data is looked for: $TORCS_DATA_DIR first, then Debian's torcs-data
TORCS_DATA_DIRS = ("/usr/share/games/torcs", "/usr/local/share/games/torcs")
TRACK_NAMES = ("speedway", "short", *TORCS_TRACKS)
_EPS = 1e-6


@struct.dataclass
class Track:
    """Segments and border pieces of a closed track (float32 arrays, ``S`` segments).

    Attributes:
      segments: per segment, side by side, ``[S, 5]``: the arc length where it starts
        (``s0``, ``s0[0] = 0``, increasing), its signed curvature (``kappa``, 0 for
        straights), its centreline start heading (``psi0``) and start point (``p0``,
        two columns), each also a property; a point's segment is read in one gather.
      length: segment lengths, ``[S]``.
      total_length: lap length (scalar).
      width: track width (scalar), the same everywhere.
      b_is_line: border pieces ``[P = 2 S]`` (left borders first, then right): 1 for a
        line segment, 0 for an arc.
      b_a, b_e: line pieces: start point and start-to-end vector, ``[P, 2]``.
      b_c, b_r: arc pieces: centre ``[P, 2]`` and radius ``[P]``.
      b_u0, b_sweep: arc pieces: unit vector from the centre to the start ``[P, 2]`` and
        the signed angle swept ``[P]`` (radians, > 0 counter-clockwise).
    """

    segments: jax.Array
    length: jax.Array
    total_length: jax.Array
    width: jax.Array
    b_is_line: jax.Array
    b_a: jax.Array
    b_e: jax.Array
    b_c: jax.Array
    b_r: jax.Array
    b_u0: jax.Array
    b_sweep: jax.Array

    @property
    def s0(self) -> jax.Array:
        """Arc length where each segment starts, ``[S]``."""
        return self.segments[:, 0]

    @property
    def kappa(self) -> jax.Array:
        """Signed curvature of each segment, ``[S]``."""
        return self.segments[:, 1]

    @property
    def psi0(self) -> jax.Array:
        """Centreline heading at each segment's start, ``[S]``."""
        return self.segments[:, 2]

    @property
    def p0(self) -> jax.Array:
        """Centreline point at each segment's start, ``[S, 2]``."""
        return self.segments[:, 3:5]

    @property
    def n_segments(self) -> int:
        """Number ``S`` of centreline segments (a static int)."""
        return self.s0.shape[0]


def _segments_from_spec(spec: Sequence[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """``(length [S], kappa [S])`` in float64 from ``("straight", L)``/``("arc", R, deg)``."""
    lengths, kappas = [], []
    for i, seg in enumerate(spec):
        kind = seg[0] if seg else None
        if kind == "straight" and len(seg) == 2 and float(seg[1]) > 0:
            lengths.append(float(seg[1]))
            kappas.append(0.0)
        elif kind == "arc" and len(seg) == 3 and float(seg[1]) > 0 and float(seg[2]) != 0:
            radius, turn = float(seg[1]), math.radians(float(seg[2]))
            lengths.append(radius * abs(turn))
            kappas.append(math.copysign(1.0 / radius, turn))
        else:
            raise ValueError(
                f"track segment {i}: expected ('straight', length > 0) or"
                f" ('arc', radius > 0, turn_deg != 0), got {seg!r}"
            )
    return np.asarray(lengths), np.asarray(kappas)


def _advance(p: np.ndarray, psi: float, length: float, kappa: float):
    """End point and heading after ``length`` metres of curvature ``kappa`` (float64)."""
    if kappa == 0.0:
        return p + length * np.array([math.cos(psi), math.sin(psi)]), psi
    psi1 = psi + kappa * length
    d = np.array([math.sin(psi1) - math.sin(psi), -(math.cos(psi1) - math.cos(psi))]) / kappa
    return p + d, psi1


def build(spec: Sequence[tuple], width: float, *, check_closed: bool = True) -> Track:
    """A :class:`Track` from a segment list; the lap starts at the origin heading +x.

    Raises ``ValueError`` for a bad segment, a non-positive width, a width that does
    not fit inside a curve (``width/2 >= radius``), or (``check_closed``) a lap whose
    end pose misses the start by more than 1 mm / 1e-6 rad.
    """
    if not (isinstance(width, int | float) and math.isfinite(width) and width > 0):
        raise ValueError(f"track width: expected a number > 0, got {width!r}")
    length, kappa = _segments_from_spec(spec)
    if np.any(np.abs(kappa) * width / 2 >= 1.0):
        raise ValueError(f"track: width {width} does not fit in a curve of radius"
                         f" {1 / np.abs(kappa).max():.1f} m (needs width/2 < radius)")
    n = len(length)
    p0 = np.zeros((n, 2))
    psi0 = np.zeros(n)
    p, psi = np.zeros(2), 0.0
    for i in range(n):
        p0[i], psi0[i] = p, psi
        p, psi = _advance(p, psi, length[i], kappa[i])
    if check_closed:
        heading_err = abs(math.remainder(psi, 2 * math.pi))
        # a simple closed lap turns by +-2 pi in all (a figure eight, 0, would cross itself)
        turns_once = abs(abs(psi) - 2 * math.pi) < 1e-6
        if np.linalg.norm(p) > 1e-3 or heading_err > 1e-6 or not turns_once:
            raise ValueError(f"track does not close: ends at {p} heading {psi:.6f} rad")
    # Border pieces, left (+width/2) then right (-width/2).
    is_line, a, e, c, r, u0, sweep = [], [], [], [], [], [], []
    for offset in (width / 2, -width / 2):
        for i in range(n):
            t = np.array([math.cos(psi0[i]), math.sin(psi0[i])])
            nu = np.array([-t[1], t[0]])
            start = p0[i] + offset * nu
            if kappa[i] == 0.0:
                is_line.append(1.0)
                a.append(start)
                e.append(length[i] * t)
                c.append(np.zeros(2))
                r.append(1.0)
                u0.append(np.array([1.0, 0.0]))
                sweep.append(0.0)
            else:
                centre = p0[i] + nu / kappa[i]
                rad = abs(1.0 / kappa[i] - offset)
                is_line.append(0.0)
                a.append(np.zeros(2))
                e.append(np.zeros(2))
                c.append(centre)
                r.append(rad)
                u0.append((start - centre) / rad)
                sweep.append(kappa[i] * length[i])
    f32 = lambda v: jnp.asarray(np.asarray(v), jnp.float32)  # noqa: E731
    s0 = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    return Track(
        segments=f32(np.column_stack([s0, kappa, psi0, np.asarray(p0)])),
        length=f32(length),
        total_length=f32(length.sum()),
        width=f32(width),
        b_is_line=f32(is_line),
        b_a=f32(a),
        b_e=f32(e),
        b_c=f32(c),
        b_r=f32(r),
        b_u0=f32(u0),
        b_sweep=f32(sweep),
    )


def speedway(width: float = SPEEDWAY_WIDTH) -> Track:
    """The default CG-Speedway-like track (about 2 km, see :data:`SPEEDWAY_HALF`)."""
    return build(SPEEDWAY_HALF + SPEEDWAY_HALF, width)


def short(width: float = SPEEDWAY_WIDTH) -> Track:
    """The short circuit for CPU budgets (about 654 m, see :data:`SHORT_HALF`)."""
    return build(SHORT_HALF + SHORT_HALF, width)


def _torcs_number(section, name: str, path: str, seg: str) -> float:
    for att in section.findall("attnum"):
        if att.get("name") == name:
            try:
                return float(att.get("val"))
            except (TypeError, ValueError):
                break
    raise ValueError(f"TORCS track {path}: segment {seg!r}: attnum {name!r} missing or not"
                     " a number")


def parse_torcs_xml(text: str, path: str = "<string>") -> tuple[tuple[tuple, ...], float]:
    """``(segments, width)`` of a TORCS track file's main track.

    Reads the ``Main Track`` section's ``width`` and its ``Track Segments`` in order:
    ``str`` (``lg``, m) becomes ``("straight", lg)``, ``lft``/``rgt`` (``radius``,
    ``arc`` in degrees; a spiral's ``end radius`` is replaced by the mean radius, which
    keeps its length) become ``("arc", radius, +-arc)``. Elevation, banking, surfaces
    and the track's side strips are not modelled. The lap starts at the first segment's
    start, where TORCS' ``distFromStart`` is 0.
    """
    # TORCS files declare external entities (&default-surfaces;) in a DOCTYPE: drop both
    text = re.sub(r"<!DOCTYPE[^\[>]*(\[.*?\])?\s*>", "", text, flags=re.S)
    text = re.sub(r"&(?!(amp|lt|gt|quot|apos|#\d+|#x[0-9a-fA-F]+);)[A-Za-z_][\w.-]*;", "", text)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ValueError(f"TORCS track {path}: not XML ({e})") from None
    main = next((x for x in root.iter("section") if x.get("name") == "Main Track"), None)
    if main is None:
        raise ValueError(f"TORCS track {path}: no 'Main Track' section")
    width = _torcs_number(main, "width", path, "Main Track")
    segs = next((x for x in main.findall("section") if x.get("name") == "Track Segments"),
                None)
    if segs is None or not segs.findall("section"):
        raise ValueError(f"TORCS track {path}: no 'Track Segments' in 'Main Track'")
    spec = []
    for seg in segs.findall("section"):
        name = seg.get("name")
        kind = next((a.get("val") for a in seg.findall("attstr") if a.get("name") == "type"),
                    None)
        if kind == "str":
            spec.append(("straight", _torcs_number(seg, "lg", path, name)))
        elif kind in ("lft", "rgt"):
            radius = _torcs_number(seg, "radius", path, name)
            has_end = any(a.get("name") == "end radius" for a in seg.findall("attnum"))
            if has_end:
                radius = 0.5 * (radius + _torcs_number(seg, "end radius", path, name))
            arc = _torcs_number(seg, "arc", path, name)
            spec.append(("arc", radius, arc if kind == "lft" else -arc))
        else:
            raise ValueError(f"TORCS track {path}: segment {name!r}: type must be str, lft or"
                             f" rgt, got {kind!r}")
    return tuple(spec), width


def from_torcs_xml(path: str, width: float | None = None) -> Track:
    """A :class:`Track` from a TORCS track XML file (see :func:`parse_torcs_xml`).

    The lap must close within 0.5 m and 1e-4 rad (TORCS' own files are written to
    close); the small remaining gap is left in place. ``width`` overrides the file's.
    """
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError as e:
        raise ValueError(f"TORCS track: cannot read {path!r} ({e.strerror})") from None
    spec, file_width = parse_torcs_xml(text, path)
    trk = build(spec, float(width if width is not None else file_width), check_closed=False)
    length, kappa = _segments_from_spec(spec)
    p, psi = np.zeros(2), 0.0
    for ln, k in zip(length, kappa, strict=True):
        p, psi = _advance(p, psi, ln, k)
    if np.linalg.norm(p) > 0.5 or abs(abs(psi) - 2 * math.pi) > 1e-4:
        raise ValueError(f"TORCS track {path}: the segments do not close (end {p}, heading"
                         f" {psi:.6f} rad)")
    return trk


def torcs_track_path(name: str) -> str:
    """The installed TORCS file of track ``name`` (e.g. ``"g-track-1"``), or ValueError.

    Looks in ``$TORCS_DATA_DIR``, then :data:`TORCS_DATA_DIRS` (Debian's ``torcs-data``
    package installs ``/usr/share/games/torcs``).
    """
    rel = TORCS_TRACKS[name]
    env = os.environ.get("TORCS_DATA_DIR")
    dirs = ((env,) if env else ()) + TORCS_DATA_DIRS
    for d in dirs:
        candidate = os.path.join(d, rel)
        if os.path.isfile(candidate):
            return candidate
    raise ValueError(f"track {name!r} is read from TORCS' data ({rel}), not found in"
                     f" {list(dirs)}: install torcs-data or set TORCS_DATA_DIR")


def by_name(name: str, width: float | None = None) -> Track:
    """The named track: ``"speedway"`` (:func:`speedway`), ``"short"`` (:func:`short`) or
    a TORCS track of :data:`TORCS_TRACKS` read from the installed TORCS data (its own
    width unless ``width`` is given)."""
    if name == "speedway":
        return speedway(SPEEDWAY_WIDTH if width is None else width)
    if name == "short":
        return short(SPEEDWAY_WIDTH if width is None else width)
    if name in TORCS_TRACKS:
        return from_torcs_xml(torcs_track_path(name), width)
    raise ValueError(f"unknown track {name!r}; expected one of {list(TRACK_NAMES)}")


# --- queries (JAX, float32, jit/vmap friendly) ---------------------------------------
def segment_index(track: Track, s: jax.Array) -> jax.Array:
    """Index of the segment holding arc length ``s`` (any real; wrapped to one lap).

    ``compare_all``: one comparison per segment, a single fused reduction. The default
    binary search is a loop of ~log2(n) steps, and the racecar calls this several times per
    step: its loops add many fusions (compile time) for the same index."""
    s_lap = jnp.mod(s, track.total_length)
    i = jnp.searchsorted(track.s0, s_lap, side="right", method="compare_all") - 1
    return jnp.clip(i, 0, track.n_segments - 1)


def curvature(track: Track, s: jax.Array) -> jax.Array:
    """Signed centreline curvature at arc length ``s`` (1/m, scalar)."""
    return track.kappa[segment_index(track, s)]


def centerline(track: Track, s: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Centreline point ``[2]`` and heading (scalar, not wrapped) at arc length ``s``."""
    i = segment_index(track, s)
    # the segment's values in ONE gather: XLA recomputes the index inside every gather
    # that reads it, so one gather instead of four
    row = track.segments[i]
    s0, k, psi0, p0 = row[0], row[1], row[2], row[3:5]
    ds = jnp.mod(s, track.total_length) - s0
    psi = psi0 + k * ds
    straight = jnp.abs(k) < 1e-9
    k_safe = jnp.where(straight, 1.0, k)
    arc = p0 + jnp.stack([jnp.sin(psi) - jnp.sin(psi0), jnp.cos(psi0) - jnp.cos(psi)]) / k_safe
    line = p0 + ds * jnp.stack([jnp.cos(psi0), jnp.sin(psi0)])
    return jnp.where(straight, line, arc), psi


def pose(track: Track, s, n, xi) -> tuple[jax.Array, jax.Array]:
    """Global position ``[2]`` and yaw of a car at ``(s, n)`` with heading error ``xi``."""
    p, psi = centerline(track, s)
    nu = jnp.stack([-jnp.sin(psi), jnp.cos(psi)])
    return p + n * nu, psi + xi


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _dot(u, v):
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def _line_hits(track: Track, o, d):
    """Ray parameter ``t`` to each line piece, ``[R, P]`` (+inf where missed)."""
    a, e = track.b_a[None], track.b_e[None]  # [1, P, 2]
    dd = d[:, None, :]  # [R, 1, 2]
    ao = a - o[None, None, :]
    den = _cross(dd, e)  # [R, P]
    ok_den = jnp.abs(den) > _EPS
    den_safe = jnp.where(ok_den, den, 1.0)
    t = _cross(ao, e) / den_safe
    u = _cross(ao, dd) / den_safe
    hit = ok_den & (t > 0) & (u >= -_EPS) & (u <= 1 + _EPS) & (track.b_is_line[None] > 0.5)
    return jnp.where(hit, t, jnp.inf)


def _arc_hits(track: Track, o, d):
    """Ray parameter ``t`` to each arc piece, ``[R, P]`` (nearest valid root, +inf if none)."""
    f = (o[None, :] - track.b_c)[None]  # [1, P, 2]
    dd = d[:, None, :]  # [R, 1, 2]
    b = _dot(dd, f)  # [R, P]
    c = _dot(f, f) - track.b_r[None] ** 2
    disc = b**2 - c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    best = jnp.full(b.shape, jnp.inf)
    sweep = track.b_sweep[None]
    for sign in (-1.0, 1.0):
        t = -b + sign * sq
        h = f + t[..., None] * dd  # hit point relative to the centre, [R, P, 2]
        u0 = track.b_u0[None]
        alpha = jnp.arctan2(_cross(u0, h), _dot(u0, h))  # angle from the arc start
        along = jnp.mod(jnp.sign(sweep) * alpha, 2 * jnp.pi)  # in the sweep's direction
        within = (along <= jnp.abs(sweep) + 1e-5) | (along >= 2 * jnp.pi - 1e-5)
        ok = (disc >= 0) & (t > 0) & within & (track.b_is_line[None] < 0.5)
        best = jnp.minimum(best, jnp.where(ok, t, jnp.inf))
    return best


def cast_rays(track: Track, origin: jax.Array, angles: jax.Array, max_range: float) -> jax.Array:
    """Distance along each ray from ``origin`` to the first border it meets.

    Args:
      track: the track.
      origin: ray origin (the car), ``[2]``.
      angles: global ray directions (radians, counter-clockwise from +x), ``[R]``.
      max_range: distances are capped here (also when no border is met).

    Returns:
      ``[R]`` distances in metres, ``<= max_range``. From a point on the track the
      first border met is where the ray leaves the track, which is what TORCS' range
      finders measure.
    """
    d = jnp.stack([jnp.cos(angles), jnp.sin(angles)], axis=-1)  # [R, 2]
    t = jnp.minimum(_line_hits(track, origin, d), _arc_hits(track, origin, d))
    return jnp.minimum(jnp.min(t, axis=-1), max_range)
