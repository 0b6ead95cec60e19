"""`placemate faces`: look at the face library without running the robot."""

from __future__ import annotations

import argparse
from pathlib import Path


def _degrees(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(d) for d in text.split(",") if d.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--degrees: expected numbers like 0,30,60; got {text!r}") from None
    bad = [d for d in out if not 0 <= d <= 119]
    if bad or not out:
        raise argparse.ArgumentTypeError(f"--degrees: each degree must be 0..119; got {text!r}")
    return out


def cli(argv: list[str]) -> int:
    from placemate.faces.library import SHEET_DEGREES

    ap = argparse.ArgumentParser(prog="placemate faces", description=(
        "Render the robot's faces: a contact sheet of confusion degrees (and the pleased face), "
        "or every face of the library as 1024 x 600 PNGs."))
    ap.add_argument("--sheet", metavar="OUT.png", help="write a contact sheet of the faces")
    ap.add_argument("--degrees", type=_degrees, default=SHEET_DEGREES,
                    help="confusion degrees on the sheet (default 0,30,60,90,119)")
    ap.add_argument("--all", metavar="DIR", help="write every face of the library into DIR")
    a = ap.parse_args(argv)
    if not a.sheet and not a.all:
        ap.error("say what to write: --sheet OUT.png and/or --all DIR")

    import cv2

    from placemate.faces.library import CONFUSION_DEGREES, Face, FaceLibrary, contact_sheet

    if a.sheet:
        out = Path(a.sheet)
        if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            ap.error(f"--sheet: name a .png or .jpg file; got {out}")
        out.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(out), contact_sheet(a.degrees)):
            print(f"cannot write {out}")
            return 1
        print(f"wrote {out} (confusion {', '.join(map(str, a.degrees))} and pleased)")
    if a.all:
        folder = Path(a.all)
        folder.mkdir(parents=True, exist_ok=True)
        library = FaceLibrary()
        faces = [Face("neutral"), Face("pleased")] + [Face("confusion", d) for d in range(CONFUSION_DEGREES)]
        for face in faces:
            name = f"{face.emotion}_{face.degree:03d}.png" if face.emotion == "confusion" else f"{face.emotion}.png"
            cv2.imwrite(str(folder / name), library.frame(face))
        print(f"wrote {len(faces)} faces to {folder}")
    return 0
