"""Copy the console's browser-test screenshots into docs/img/ as small PNGs (for docs/console.md).

Run the browser tests first (they write test-artifacts/*.png), then::

    .venv/bin/python scripts/console_screenshots.py

Each image is reduced to a 128-colour palette (and, when still over the limit, scaled down) so it
stays under 200 KB. A missing screenshot is a one-line error naming it (exit 2).
"""

from __future__ import annotations

import io
import pathlib
import sys

from PIL import Image

ROOT = pathlib.Path(__file__).resolve().parents[1]
ART, OUT = ROOT / "test-artifacts", ROOT / "docs" / "img"
LIMIT = 200_000  # bytes per image
#: test artifact -> docs image, and the crop height in pixels (None: the whole screenshot)
IMAGES = {
    "console-plan-seven.png": ("console_plan.png", 900),
    "console-curve-log.png": ("console_curve_log.png", None),
    "console-run-level-warning.png": ("console_level_warning.png", None),
    "console-run-controls.png": ("console_run_controls.png", None),
    "console-run-door-teleop.png": ("console_door_teleop.png", 1000),
    "console-run-holding.png": ("console_holding.png", 700),
}


def shrink(src: pathlib.Path, crop: int | None) -> bytes:
    """``src`` as a palette PNG under :data:`LIMIT` bytes (cropped to ``crop`` rows first)."""
    img = Image.open(src).convert("RGB")
    if crop is not None and img.height > crop:
        img = img.crop((0, 0, img.width, crop))
    scale = 1.0
    while True:
        im = img if scale == 1.0 else img.resize((round(img.width * scale), round(img.height * scale)), Image.LANCZOS)
        buf = io.BytesIO()
        im.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(buf, "PNG", optimize=True)
        if buf.tell() < LIMIT or scale < 0.3:
            return buf.getvalue()
        scale *= 0.85


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, (dest, crop) in IMAGES.items():
        src = ART / name
        if not src.exists():
            print(f"{src}: missing (run the console's browser tests first)", file=sys.stderr)
            return 2
        data = shrink(src, crop)
        (OUT / dest).write_bytes(data)
        print(f"written to {OUT / dest} ({len(data) // 1000} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
