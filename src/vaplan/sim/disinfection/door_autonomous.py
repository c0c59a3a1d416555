"""The autonomous modules P1-P7 of the disinfection cell (section 5.2): the robot's perception of the
RGB-D frame (:mod:`~vaplan.sim.disinfection.door_perception`) and the thesis' sliding-mode
controllers (:mod:`vaplan.control`, Eq. 4.15-4.25).

Each ``auto_*(st, rng)`` returns ``(verdict, seconds)``: ``"ok"`` or a fault's reason, and the
robot's processing time (:data:`PROCESS_S` per analysed frame) on top of the physics time; the
judge decides what happened after.
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.sim.disinfection import door_perception as vis
from vaplan.sim.disinfection.coverage import coverage_path
from vaplan.sim.disinfection.door_arm import move_arm, solve_ik
from vaplan.sim.disinfection.door_judge import JUDGE, Judge
from vaplan.sim.disinfection.door_motion import cam_to_world, follow, run_for, servo_nozzle
from vaplan.sim.disinfection.door_state import MODULE_TIMEOUT, TrialState
from vaplan.sim.disinfection.door_world import CAMERA_STANDOFF, SPRAY_STANDOFF

__all__ = ["AUTONOMOUS", "PROCESS_S", "BOUNDS_FRAMES", "look", "auto_target_haar"]

#: Robot processing time per analysed frame, seconds (docs/disinfection_cell.md, "Time"): the
#: world goes on under the last command while a frame is analysed, so a closed loop runs at
#: this period.
PROCESS_S = 0.5
#: Frames P4 pools at least.
BOUNDS_FRAMES = 4
#: P4's region: the colour image's clipped highlights bridge it (a metal grip's highlight has no
#: depth), and it keeps the pixels standing at least this fraction of its 90th percentile proud
#: of the door (a lock or a plate touching the grip in the picture is not the grip).
BOUNDS_BRIDGE, BOUNDS_SPLIT = True, 0.5
#: The bridge: a clipped pixel and this many pixels around it (the depth camera loses a clipped
#: pixel and its neighbours: ``door_world``'s saturation holes, dilated one pixel).
BRIDGE_PX = 1


def look(st: TrialState, *, every: bool = False, sigmas: float = 0.0, highlights: bool = False, split: float = 0.0):
    """The robot's analysis of a fresh frame: (frame, plane, handle detection), the detection the
    largest region (``every``: the list of every region, largest first). ``sigmas`` > 0: a
    region must stand that many of the depth camera's range noise (its datasheet's law at the
    door plane's distance, :func:`range_noise`) proud of the door, and at least 1.5 cm.
    ``highlights``: the colour image's clipped pixels without depth bridge a region
    (:func:`~vaplan.sim.disinfection.door_perception.handle_candidates`' ``bridge``); ``split``:
    its ``split``."""
    c = st.cell
    f = c.frame()
    plane = vis.door_plane(f.depth, f.focal)
    proud = (max(0.015, sigmas * range_noise(c, plane.distance)) if plane is not None else 0.015, 0.15)
    bridge = None
    if highlights and f.rgb is not None:
        from scipy import ndimage

        from vaplan.sim.disinfection.door_world import SATURATED

        # a highlight and the pixels the depth camera loses around it bridge a region
        bridge = ndimage.binary_dilation(f.rgb.max(axis=2) >= SATURATED, iterations=BRIDGE_PX)
    found = vis.handle_candidates(f.depth, f.focal, plane, proud=proud, limit=None if every else 1, bridge=bridge,
                                  split=split) if plane is not None else []
    if every:
        return f, plane, found
    return f, plane, (found[0] if found else None)

def range_noise(cell, z: float) -> float:
    """The depth camera's range noise (m, one standard deviation) at distance ``z``, as its
    datasheet gives it: ``z^2 * subpixel / (focal * baseline)``."""
    from vaplan.sim.disinfection.door_world import STEREO_BASELINE, STEREO_SUBPIXEL

    return z * z * STEREO_SUBPIXEL / (cell.focal * STEREO_BASELINE)


def base_errors(st: TrialState, f, plane):
    """Thesis base-controller errors (m): lateral offset of the target (right positive), the
    distance still to go, and the left/right edge distances minus the stand-off (the δH proxy)."""
    left, _centre, right = vis.hud_distances(f.depth)
    ex = 0.0
    if st.target is not None:
        ex = -float(st.cell.to_base(st.target)[1])
    ey = plane.distance - CAMERA_STANDOFF
    ey1 = (left if math.isfinite(left) else plane.distance) - CAMERA_STANDOFF
    ey2 = (right if math.isfinite(right) else plane.distance) - CAMERA_STANDOFF
    return ex, ey, ey1, ey2

def auto_target(st: TrialState, rng):
    """P1: find the handle in up to three frames."""
    extra = 0.0
    for _ in range(3):
        f, plane, det = look(st)
        run_for(st, PROCESS_S)
        if det is not None:
            cen, _ = vis.handle_bounds(det)
            st.target = cam_to_world(st.cell, cen)
            return "ok", extra
    return "target not found", extra

_CASCADE = None


def auto_target_haar(st: TrialState, rng, cascade=None):
    """P1 by the thesis' method (section 4.1.7): the Haar cascade
    (:mod:`~vaplan.sim.disinfection.door_haar`) on the grey colour image, the strongest box in up to
    three frames; the target is the near side of the depth in the box's middle (30th percentile
    of its valid depth)."""
    global _CASCADE
    from vaplan.sim.disinfection.door_haar import grey, load_cascade

    if cascade is None:
        if _CASCADE is None:
            _CASCADE = load_cascade()
        cascade = _CASCADE
    c = st.cell
    for _ in range(3):
        f = c.frame()
        run_for(st, PROCESS_S)
        boxes = cascade.detect(grey(f.rgb), max_size=min(c.height, c.width) // 2)
        if not boxes:
            continue
        c0, r0, c1, r1 = boxes[0][1]
        m0, m1 = (3 * c0 + c1) // 4, (c0 + 3 * c1) // 4
        n0, n1 = (3 * r0 + r1) // 4, (r0 + 3 * r1) // 4
        win = f.depth[max(0, n0):n1 + 1, max(0, m0):m1 + 1]
        z = win[np.isfinite(win) & (win > 0.05)]
        if z.size == 0:
            continue
        d = float(np.percentile(z, 30))
        col, row = (c0 + c1) / 2, (r0 + r1) / 2
        cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
        st.target = cam_to_world(c, [(col - cx) / f.focal * d, (cy - row) / f.focal * d, d])
        return "ok", 0.0
    return "target not found", 0.0

def auto_align(st: TrialState, rng):
    """P2: align the base parallel to the door at the stand-off (Eq. 4.15-4.19, 4.24)."""
    from vaplan.control import DisinfectionBaseController

    ctl = DisinfectionBaseController(moving_mass=3.0)
    c = st.cell
    extra = 0.0
    for _ in range(int(MODULE_TIMEOUT / PROCESS_S)):
        f, plane, det = look(st)
        if plane is None:
            return "door plane lost", extra
        if det is not None:
            cen, _ = vis.handle_bounds(det)
            st.target = cam_to_world(c, cen)
        ex, ey, ey1, ey2 = base_errors(st, f, plane)
        if abs(ey) < 0.02 and abs(plane.yaw) < math.radians(1.0):
            return "ok", extra
        cmd = ctl.command(ex, ey, ey1, ey2)
        fwd = cmd.vy if abs(ey) > 0.05 else float(np.clip(1.0 * ey, -0.05, 0.05))
        yaw_rate = -cmd.wz if abs(ey) < 0.25 else 0.0
        if abs(ey) < 0.25 and abs(plane.yaw) > math.radians(1.0) and abs(yaw_rate) < 0.02:
            yaw_rate = 0.02 * math.copysign(1.0, plane.yaw)
        c.drive(fwd, -cmd.vx, yaw_rate)
        run_for(st, PROCESS_S)  # until the next frame is analysed
        if c.collisions:
            return JUDGE.collision(st), extra
    return "alignment timeout", extra

#: The tracker's handle prior (P3): door hardware is mounted 0.86-1.22 m above the floor (the
#: ADA Standards' 34-48 in, section 404.2.7), widened by the robot's calibration error; a grip
#: region is 3-40 cm across on its long side.
HANDLE_HEIGHT, HANDLE_SIZE = (0.80, 1.28), (0.03, 0.40)
#: P3's detection threshold: a region stands this many range-noise deviations proud of the door.
TRACK_SIGMAS = 2.5
#: P3's association gate (m): a region this near the track continues it.
TRACK_GATE = 0.10
#: Frames a track needs before the robot drives on it, and frames without it that lose it.
TRACK_CONFIRM, TRACK_LOST = 2, 4
#: Beyond this camera distance to the door (m) an unconfirmed tracker creeps towards the door
#: (the stereo noise falls with the square of the distance).
TRACK_APPROACH = 1.2


def _track_candidates(st: TrialState, found) -> list[tuple[np.ndarray, int]]:
    """P3's candidate regions as ``(world centre, pixels)``, those fitting the handle prior."""
    out = []
    cens, halves = vis.regions_bounds(found)
    for det, cen, half in zip(found, cens, halves, strict=True):
        long_side = 2 * float(max(half[0], half[1]))
        if not HANDLE_SIZE[0] <= long_side <= HANDLE_SIZE[1]:
            continue
        w = cam_to_world(st.cell, cen)
        if HANDLE_HEIGHT[0] <= w[2] <= HANDLE_HEIGHT[1]:
            out.append((w, det.area))
    return out


def auto_track(st: TrialState, rng):
    """P3: correct the tracking and centre the handle on the arm's line at the working distance.

    A tracker over the frames: the regions fitting a handle's size and mounting height
    (:data:`HANDLE_SIZE`, :data:`HANDLE_HEIGHT`) are candidates; the track starts on the one
    nearest P1's estimate (within 25 cm) or else the largest, a region standing
    :data:`TRACK_SIGMAS` range-noise deviations proud of the door, continues on the candidate nearest
    it (within :data:`TRACK_GATE`), and is confirmed after :data:`TRACK_CONFIRM` frames; an
    unconfirmed track is dropped after a miss. Unconfirmed far from the door, the robot creeps
    towards it, squaring up to the door plane; confirmed, it drives the track onto the arm's
    line. The track is lost (the fault) after :data:`TRACK_LOST` frames without it: the blur of
    the base's motion, the highlights' holes, the handle leaving the picture."""
    c = st.cell
    track: np.ndarray | None = None
    hits = misses = 0
    for _ in range(int(MODULE_TIMEOUT / PROCESS_S)):
        f, plane, found = look(st, every=True, sigmas=TRACK_SIGMAS)
        cands = _track_candidates(st, found)
        near = None
        if track is not None and cands:
            d = [float(np.linalg.norm(w - track)) for w, _ in cands]
            k = int(np.argmin(d))
            if d[k] < TRACK_GATE:
                near = cands[k][0]
        if near is not None:
            track = 0.5 * (track + near) if hits >= TRACK_CONFIRM else near
            hits, misses = hits + 1, 0
        else:
            misses += 1
            if hits >= TRACK_CONFIRM:
                if misses >= TRACK_LOST:
                    return "tracking lost", 0.0
            else:
                track, hits = None, 0
                if cands:
                    seed = st.target
                    pick = None
                    if seed is not None:
                        d = [float(np.linalg.norm(w - seed)) for w, _ in cands]
                        if min(d) < 0.25:
                            pick = cands[int(np.argmin(d))][0]
                    track, hits, misses = (pick if pick is not None else cands[0][0]), 1, 0
        yaw = plane.yaw if plane is not None else 0.0
        e_fwd = float(plane.distance - CAMERA_STANDOFF) if plane is not None else 0.0
        if track is None or hits < TRACK_CONFIRM:
            far = plane is not None and plane.distance > TRACK_APPROACH
            c.drive(0.10 if far else 0.0, 0.0, float(np.clip(0.8 * yaw, -0.1, 0.1)))
            run_for(st, PROCESS_S)
            if c.collisions:
                return JUDGE.collision(st), 0.0
            continue
        st.target = track
        e_lat = float(c.to_base(track)[1])
        if abs(e_lat) < 0.015 and abs(e_fwd) < 0.02:
            c.hold()
            return "ok", 0.0
        c.drive(float(np.clip(1.2 * e_fwd, -0.15, 0.15)), float(np.clip(1.2 * e_lat, -0.15, 0.15)),
                float(np.clip(0.8 * yaw, -0.1, 0.1)))
        run_for(st, PROCESS_S)
        if c.collisions:
            return JUDGE.collision(st), 0.0
    return "tracking timeout", 0.0

def auto_bounds(st: TrialState, rng):
    """P4: the handle's extent and pose from the depth region, pooled over frames until the
    estimate is steady (its centre moving less than 5 mm as a frame is added, at least
    :data:`BOUNDS_FRAMES` frames, at most four times as many)."""
    pts = []
    last = None
    for _ in range(4 * BOUNDS_FRAMES):
        f, plane, det = look(st, highlights=BOUNDS_BRIDGE, split=BOUNDS_SPLIT)
        run_for(st, PROCESS_S)
        if det is not None:
            pts.append(det.points)
            cen, _ = vis.handle_bounds(vis.HandleDetection((0.0, 0.0), (0, 0, 0, 0), 0, np.concatenate(pts)))
            if last is not None and len(pts) >= BOUNDS_FRAMES and np.linalg.norm(cen - last) < 0.005:
                break
            last = cen
    if not pts:
        return "handle not found for bounds", 0.0
    det = vis.HandleDetection((0.0, 0.0), (0, 0, 0, 0), 0, np.concatenate(pts))
    cen, half = vis.handle_bounds(det)
    st.centre = cam_to_world(st.cell, cen)
    st.half = np.array([half[2], half[0], half[1]])  # world x (depth), y (width), z (height)
    return "ok", 0.0

#: P5's approach pose: the nozzle this far (m) back from the coverage start, towards the robot,
#: aimed at the handle (the selected mode's tool orientation; P6 closes the rest).
APPROACH_CLEARANCE = 0.15


def _planned_reach(st: TrialState, goal, aim) -> bool:
    """The arm to the joint positions that put the nozzle at ``goal`` aimed at ``aim`` (the
    robot's inverse kinematics), planned, executed and settled (:func:`move_arm`)."""
    q = solve_ik(st.cell, goal, aim)
    return move_arm(st, q).ok


def auto_mode(st: TrialState, rng):
    """P5: the coverage model by the bounds' aspect ratio (a frame's analysis), then the arm into
    the model's approach pose (:data:`APPROACH_CLEARANCE` before its start, aimed at the handle)."""
    if st.half is None:
        return "no kinematic bounds", PROCESS_S
    st.model = vis.classify_handle(st.half[1], st.half[2])
    start = Judge.start_point(st)
    if start is not None and st.centre is not None:
        yaw = st.cell.base_pose[2]
        back = start - APPROACH_CLEARANCE * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        _planned_reach(st, back, st.centre)
        if st.cell.collisions:
            return JUDGE.collision(st), PROCESS_S
    return "ok", PROCESS_S

def auto_place(st: TrialState, rng):
    """P6: the nozzle to the coverage start, aimed at the handle: a planned arm motion there, then
    Eq. 4.25's near-region servo on the rest."""
    start = Judge.start_point(st)
    if start is None:
        return "no coverage plan", 0.0
    aim = st.centre
    _planned_reach(st, start, aim)
    if st.cell.collisions:
        return JUDGE.collision(st), PROCESS_S
    ok = servo_nozzle(st, start, aim, timeout=20.0)
    if st.cell.collisions:
        return JUDGE.collision(st), PROCESS_S
    return ("ok" if ok else "placement timeout"), PROCESS_S

def auto_cover(st: TrialState, rng):
    """P7: the conic-prism loop with the spray on."""
    if st.centre is None or st.half is None:
        return "no coverage plan", 0.0
    pos, aims = coverage_path(st.centre, st.half, st.model or "knob", standoff=SPRAY_STANDOFF)
    if not follow(st, pos, aims, speed=0.06):
        return JUDGE.collision(st), 0.0
    return "ok", 0.0

AUTONOMOUS = {"P1": auto_target, "P2": auto_align, "P3": auto_track, "P4": auto_bounds, "P5": auto_mode,
         "P6": auto_place, "P7": auto_cover}
