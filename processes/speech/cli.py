"""`placemate parse TEXT [--json]` and `placemate hear AUDIO [--json]` (DESIGN §8).

Object names come from `--objects`, else from a deploy file's scene (`--deploy`), else the
default scene. `--json` prints `{"text", "affirm", "refs": [{"dir", "ref"}]}` per utterance,
one line each.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from placemate.runtime.config import DEFAULT_OBJECTS, ConfigError, SceneConfig, load_deploy
from placemate.runtime.messages import ROBOT_REF, Expression


def _scene(a: argparse.Namespace) -> tuple[list[str], dict[str, str]]:
    scene = SceneConfig()
    if a.deploy:
        scene = load_deploy(a.deploy).scene
    objects = [o.name for o in scene.objects] if scene.objects else [o.name for o in DEFAULT_OBJECTS]
    if a.objects:
        objects = [o.strip() for o in a.objects.split(",") if o.strip()]
    synonyms = {scene.held: ROBOT_REF} if scene.held else {}
    for pair in a.synonym:
        spoken, sep, name = pair.partition("=")
        if not sep or not spoken.strip() or not name.strip():
            raise ConfigError("--synonym", f"is SPOKEN=OBJECT, e.g. mug=cup; got {pair!r}")
        synonyms[spoken.strip()] = name.strip()
    return objects, synonyms


def _plain(e: Expression) -> dict[str, Any]:
    return {"text": e.text, "affirm": e.affirm, "refs": [r.to_wire() for r in e.refs]}


def _human(e: Expression, note: str = "") -> str:
    affirm = {True: "yes", False: "no", None: "-"}[e.affirm]
    refs = ", ".join(f"{r.dir} of {r.ref}" if r.dir in ("left", "right") else
                     f"{r.dir} {r.ref}" for r in e.refs) or "-"
    return f"{e.text!r}: affirm {affirm}; refs {refs}{note}"


def _parser(prog: str, what: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"placemate {prog}", description=what)
    p.add_argument("--json", action="store_true", help="print JSON, one object per utterance")
    p.add_argument("--objects", default="", help="comma-separated scene object names")
    p.add_argument("--synonym", action="append", default=[], metavar="SPOKEN=OBJECT",
                   help="another name for an object, e.g. mug=cup (repeatable)")
    p.add_argument("--deploy", default="", help="take the objects from this deploy file's scene")
    return p


def cmd_parse(argv: list[str]) -> int:
    p = _parser("parse", "what the language parser makes of a sentence")
    p.add_argument("text", nargs="+", help="the sentence")
    a = p.parse_args(argv)
    from placemate.processes.speech.parser import parse

    objects, synonyms = _scene(a)
    e = parse(" ".join(a.text), objects, synonyms)
    print(json.dumps(_plain(e)) if a.json else _human(e))
    return 0


def cmd_hear(argv: list[str]) -> int:
    p = _parser("hear", "recognise (pocketsphinx) and parse one audio file or a folder of clips")
    p.add_argument("audio", help="a WAV file (any rate, mono or stereo) or a folder of them")
    a = p.parse_args(argv)
    from placemate.drivers.speech.recognizer import Recognizer, RecognizerConfig, read_wav
    from placemate.drivers.speech.wav import audio_files
    from placemate.processes.speech.parser import parse

    objects, synonyms = _scene(a)
    try:
        files = audio_files(a.audio)
    except ValueError as e:
        print(f"placemate hear: {str(e).removeprefix('path: ')}", file=sys.stderr)
        return 2
    recognizer = Recognizer(objects, synonyms, RecognizerConfig(),
                            Path(".placemate") / "cache" / "speech")
    for f in files:
        try:
            samples = read_wav(f)
        except ValueError as err:
            print(f"placemate hear: {err}", file=sys.stderr)
            return 2
        heard = list(recognizer.utterances(samples))
        if not heard:
            nothing = Expression("", None, ())
            print(json.dumps(_plain(nothing)) if a.json else f"{f.name}: nothing heard")
        for h in heard:
            expr = parse(h.text, objects, synonyms) if h.accepted else Expression(h.text, None, ())
            if a.json:
                print(json.dumps(_plain(expr)))
            else:
                note = f" (rejected: {h.rejected})" if h.rejected else ""
                print(f"{f.name} {h.start:.2f}-{h.end:.2f} s: {_human(expr, note)}")
    return 0


def cli(argv: list[str]) -> int:
    """argv[0] is the subcommand: parse or hear."""
    commands = {"parse": cmd_parse, "hear": cmd_hear}
    if not argv or argv[0] not in commands:
        print(f"usage: placemate {{{','.join(commands)}}} ...", file=sys.stderr)
        return 2
    try:
        return commands[argv[0]](argv[1:])
    except ConfigError as e:
        print(f"placemate {argv[0]}: {e}", file=sys.stderr)
        return 2
