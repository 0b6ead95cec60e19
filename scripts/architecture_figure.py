"""Draw docs/architecture.png: placemate's layers, and its processes on the bus.

    .venv/bin/python scripts/architecture_figure.py [OUT.png]

Only matplotlib (a dependency of placemate). Edit the tables below when a layer, a
process or a key changes, and run it again.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "architecture.png"

# Top to bottom: (layer, [(folder, what it holds)]); a layer imports only the layers below it.
LAYERS = [
    ("application", [("app/", "CLI, demo, trials, evaluator,\nbenchmark registry, certs")]),
    ("processes", [("processes/<name>/", "pure domain logic + a thin main.py\nthat wires it to the bus")]),
    ("drivers", [("drivers/<kind>/",
                  "kinect, speech, arm, face: one config\nclass per driver; sim/: the simulated person")]),
    ("base", [("runtime/", "messages + codec, config, bus, node, process\nhost, supervisor, recording; "
                          "the shared\ndomain: grid, frames, entropy, vocabulary"),
              ("faces/", "the face library\n(OpenCV drawing)")]),
]
LAYER_COLOURS = ["#f4d6a0", "#c9e3c0", "#bcd4ec", "#ddd0ea"]

# (process, drivers, publishes, hears); the bus carries msgpack maps on keys under ns/.
PROCESSES = [
    ("tracking", "sim | file\ncamera | bus", ["kinect/skeleton", "gesture/pointing"],
     ["trial/control*", "planner/action*", "sensor/skeleton (bus)"]),
    ("speech", "sim | text\nwav | mic", ["speech/utterance", "language/expression"],
     ["scene", "planner/action", "trial/control*"]),
    ("planner", "(none)", ["scene", "planner/belief", "planner/action", "arm/command", "trial/event"],
     ["gesture/pointing", "language/expression", "arm/state", "trial/control", "arm/clearance (query)"]),
    ("arm", "pybullet | franka\nfile", ["arm/state", "arm/clearance\n (queryable)"], ["arm/command"]),
    ("face", "web | file", [], ["scene", "planner/belief", "planner/action", "arm/state",
                                "trial/control", "trial/event"]),
]


def box(ax: plt.Axes, x: float, y: float, w: float, h: float, colour: str, **kw: object) -> None:
    ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.008,rounding_size=0.015",
                                facecolor=colour, edgecolor="#444444", linewidth=1.0, **kw))


def draw_layers(ax: plt.Axes) -> None:
    ax.set_title("Layers: imports go down only", fontsize=13, loc="left")
    band_h, gap, top = 0.18, 0.055, 0.96
    for i, ((layer, folders), colour) in enumerate(zip(LAYERS, LAYER_COLOURS, strict=True)):
        y = top - (i + 1) * band_h - i * gap
        ax.text(0.0, y + band_h / 2, layer, rotation=90, ha="center", va="center", fontsize=11,
                fontweight="bold")
        widths = [0.88] if len(folders) == 1 else [0.58, 0.28]  # base: runtime/ needs the room
        for j, (folder, what) in enumerate(folders):
            x = 0.07 + sum(widths[:j]) + 0.02 * j
            box(ax, x, y, widths[j], band_h, colour)
            ax.text(x + 0.02, y + band_h - 0.035, folder, fontsize=11, family="monospace",
                    fontweight="bold", va="top")
            ax.text(x + 0.02, y + band_h - 0.075, what, fontsize=9, va="top", linespacing=1.3)
        if i < len(LAYERS) - 1:
            ax.add_patch(FancyArrowPatch((0.5, y - 0.002), (0.5, y - gap + 0.002), arrowstyle="-|>",
                                         mutation_scale=18, linewidth=1.5, color="#444444"))
    ax.text(0.07, 0.0, "placemate/ links each folder (and deploy/) into the one import root\n"
            "placemate.*; tests/ stands outside the layers.", fontsize=9, va="bottom", style="italic")


def draw_bus(ax: plt.Axes) -> None:
    ax.set_title("Processes on the bus (zenoh, msgpack, keys under ns/)", fontsize=13, loc="left")
    box(ax, 0.05, 0.88, 0.9, 0.1, "#eeeeee")
    ax.text(0.5, 0.93, "supervisor: starts each process from the deploy file, watches its liveliness\n"
            "token ns/alive/<process>, restarts it by policy; answers ns/supervisor/status",
            ha="center", va="center", fontsize=9, linespacing=1.3)

    bus_y = 0.52
    ax.add_patch(FancyBboxPatch((0.02, bus_y - 0.02), 0.96, 0.04, boxstyle="round,pad=0,rounding_size=0.02",
                                facecolor="#555555", edgecolor="none"))
    ax.text(0.5, bus_y, "zenoh bus", color="white", ha="center", va="center", fontsize=10, fontweight="bold")

    n = len(PROCESSES)
    w = 0.9 / n
    for i, (name, drivers, publishes, hears) in enumerate(PROCESSES):
        x = 0.05 + i * w
        cx = x + (w - 0.015) / 2
        box(ax, x, 0.57, w - 0.015, 0.27, "#c9e3c0")
        ax.text(cx, 0.825, name, ha="center", va="top", fontsize=11, fontweight="bold")
        ax.text(cx, 0.785, "drivers:\n" + drivers, ha="center", va="top", fontsize=8, linespacing=1.2,
                color="#1f4e79")
        ax.text(x + 0.008, 0.695, "puts:\n" + ("\n".join(publishes) if publishes else "(nothing)"),
                va="top", fontsize=7, family="monospace", linespacing=1.15)
        ax.plot([cx, cx], [0.57, bus_y + 0.02], color="#555555", linewidth=1.2)
        ax.plot([cx, cx], [0.882, 0.84], color="#999999", linewidth=0.8, linestyle=":")
        ax.text(x + 0.008, bus_y - 0.05, "hears:\n" + "\n".join(hears), va="top", fontsize=7,
                family="monospace", linespacing=1.15)
    ax.text(0.05, 0.1, "* sim drivers only: the simulated person follows the trial.\n"
            "Any client (placemate trial, demo, pub, echo, or any zenoh + msgpack program)\n"
            "puts trial/control and watches every key.", fontsize=9, va="top", linespacing=1.3)


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else OUT
    fig, (left, right) = plt.subplots(1, 2, figsize=(15, 6.2), gridspec_kw={"width_ratios": [1, 1.35]})
    for ax in (left, right):
        ax.set_xlim(-0.03, 1.0)
        ax.set_ylim(0.0, 1.0)
        ax.axis("off")
    draw_layers(left)
    draw_bus(right)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
