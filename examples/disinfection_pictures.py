"""Draw docs/disinfection_cell.png (the cell and the dose maps) and docs/disinfection_hud.png.

Run from the repository root: ``MUJOCO_GL=egl python examples/disinfection_pictures.py``.
"""

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vaplan.sim.disinfection.coverage import DOSE_S, coverage_path  # noqa: E402
from vaplan.sim.disinfection.door_autonomous import AUTONOMOUS  # noqa: E402
from vaplan.sim.disinfection.door_motion import follow  # noqa: E402
from vaplan.sim.disinfection.door_state import TrialState  # noqa: E402
from vaplan.sim.disinfection.door_world import SPRAY_STANDOFF, DoorCell, generate_door_scene  # noqa: E402


def unrolled(kind, dose):
    """The grip's surface unrolled: angle round its axis (or longitude/latitude for a knob)."""
    n, pt = dose.normals, dose.points
    if kind == "lever":
        return (np.degrees(np.arctan2(n[:, 2], -n[:, 0])), 100 * (pt[:, 1] - pt[:, 1].mean()),
                "angle round the lever (deg, 0 = facing the robot)", "along the lever (cm)")
    if kind == "bar":
        return (np.degrees(np.arctan2(n[:, 1], -n[:, 0])), 100 * (pt[:, 2] - pt[:, 2].mean()),
                "angle round the bar (deg, 0 = facing the robot)", "along the bar (cm)")
    return (np.degrees(np.arctan2(n[:, 1], -n[:, 0])), np.degrees(np.arcsin(np.clip(n[:, 2], -1, 1))),
            "longitude (deg, 0 = facing the robot)", "latitude (deg)")


def main():
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    hud = None
    for k, kind in enumerate(("lever", "knob", "bar")):
        cell = DoorCell(generate_door_scene(kind, seed=11 + k), seed=k)
        st = TrialState("pictures", cell)
        rng = np.random.default_rng(k)
        for sub in ("P1", "P2", "P3", "P4", "P5", "P6"):
            AUTONOMOUS[sub](st, rng)
            cell.hold()
            cell.advance(2)
        pos, aims = coverage_path(st.centre, st.half, st.model, standoff=SPRAY_STANDOFF)
        follow(st, pos[:20], aims[:20], speed=0.06)
        view = cell.overview(azimuth=25 + 10 * k, elevation=-18)
        if k == 0:
            hud = cell.frame().rgb
        follow(st, pos[19:], aims[19:], speed=0.06)
        axes[0, k].imshow(view)
        axes[0, k].set_title(f"{kind}: the cell during P7")
        axes[0, k].axis("off")
        u, v, xl, yl = unrolled(kind, cell.dose)
        covered = cell.dose.dose >= DOSE_S
        dots = axes[1, k].scatter(u, v, c=np.minimum(cell.dose.dose / DOSE_S, 1.0), cmap="viridis", s=14,
                                  vmin=0, vmax=1)
        axes[1, k].set_title(f"{kind}: dose map after P7, coverage {100 * covered.mean():.0f}%")
        axes[1, k].set_xlabel(xl)
        axes[1, k].set_ylabel(yl)
        if k == 2:
            fig.colorbar(dots, ax=axes[1, k], label="dose / required")
    fig.tight_layout()
    fig.savefig("docs/disinfection_cell.png", dpi=70)
    fig2, ax2 = plt.subplots(1, 1, figsize=(5, 3.8))
    ax2.imshow(hud)
    ax2.set_title("mast camera (the operator's HUD) during P7")
    ax2.axis("off")
    fig2.tight_layout()
    fig2.savefig("docs/disinfection_hud.png", dpi=70)


if __name__ == "__main__":
    main()
