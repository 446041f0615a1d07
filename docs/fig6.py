"""docs/images/fig6-a.png and fig6-b.png: the paper's Fig. 6 pair, four frames of each run side by
side at the same simulated times (0.52, 1.04, 2.08 and 3.00 s).

    target/release/launch run launch/crack-a.toml && target/release/launch run launch/crack-b.toml
    python3 docs/fig6.py          (needs Pillow: pip install pillow)
"""

from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
STEPS = (546, 1092, 2184, 3150)
CROP = (80, 110, 720, 550)  # the block in the 800×600 frames
SIZE = (400, 275)

for variant in "ab":
    frames = [
        Image.open(ROOT / f"out/crack-{variant}/frame_{s:06d}.png").convert("RGB").crop(CROP).resize(SIZE, Image.LANCZOS)
        for s in STEPS
    ]
    strip = Image.new("RGB", (SIZE[0] * len(frames), SIZE[1]), "white")
    for i, f in enumerate(frames):
        strip.paste(f, (i * SIZE[0], 0))
    strip.save(ROOT / f"docs/images/fig6-{variant}.png", optimize=True)
