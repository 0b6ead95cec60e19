"""`placemate parse TEXT [--json]` and `placemate hear AUDIO [--json]` (docs/speech.md).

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

from placemate.drivers.speech import RECOGNIZERS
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


def _report(h: Any, where: str, objects: list[str], synonyms: dict[str, str], as_json: bool) -> None:
    """One heard utterance, as the speech process would take it."""
    from placemate.processes.speech.main import sure_of_answer
    from placemate.processes.speech.parser import parse

    expr = parse(h.text, objects, synonyms) if not h.rejected else Expression(h.text, None, ())
    unsure = not sure_of_answer(expr, h, objects, synonyms)
    if unsure:  # as the speech process does: the robot may ask again
        expr = Expression(h.text, None, ())
    if as_json:
        print(json.dumps(_plain(expr)), flush=True)
    else:
        note = f" (rejected: {h.rejected})" if h.rejected else ""
        note += " (an answer too unsure to take)" if unsure else ""
        print(f"{where}: {_human(expr, note)}", flush=True)


def cmd_hear(argv: list[str]) -> int:
    p = _parser("hear", "recognise and parse audio files, or a live microphone")
    p.add_argument("audio", nargs="?", default="",
                   help="a WAV file (any rate, mono or stereo) or a folder of them")
    p.add_argument("--mic", nargs="?", const="", default=None, metavar="DEVICE",
                   help="listen to a microphone (index or part of its name; none: the default "
                        "input) and print each utterance as it is heard, until Ctrl-C")
    p.add_argument("--recognizer", choices=RECOGNIZERS, default=RECOGNIZERS[0],
                   help="which recogniser (docs/speech.md compares them)")
    a = p.parse_args(argv)
    if (a.mic is None) == (not a.audio):
        p.error("give an audio file or folder, or --mic [DEVICE]")
    objects, synonyms = _scene(a)
    if a.mic is not None:
        return _hear_mic(a, objects, synonyms)
    from placemate.drivers.speech import WavSpeechConfig, make_recognizer
    from placemate.drivers.speech.recognizer import read_wav
    from placemate.drivers.speech.wav import audio_files

    try:
        files = audio_files(a.audio)
    except ValueError as e:
        print(f"placemate hear: {str(e).removeprefix('path: ')}", file=sys.stderr)
        return 2
    config = WavSpeechConfig(path=a.audio, recognizer=a.recognizer)
    try:
        recognizer = make_recognizer(config, objects, synonyms, Path(".placemate") / "cache" / "speech")
    except ValueError as e:
        print(f"placemate hear: {e}", file=sys.stderr)
        return 2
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
            _report(h, f"{f.name} {h.start:.2f}-{h.end:.2f} s", objects, synonyms, a.json)
    return 0


def _hear_mic(a: argparse.Namespace, objects: list[str], synonyms: dict[str, str]) -> int:
    import logging
    import threading
    import time

    from placemate.drivers.speech import MicSpeechConfig, SceneInfo, make_speech
    from placemate.runtime.config import TableConfig

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    scene = SceneInfo(objects={o: (0.0, 0.0) for o in objects}, table=TableConfig(), synonyms=synonyms)
    try:
        driver = make_speech(MicSpeechConfig(device=a.mic, recognizer=a.recognizer), scene,
                             Path(".placemate") / "cache" / "speech")
    except ValueError as e:
        print(f"placemate hear: {e}", file=sys.stderr)
        return 2
    t0 = time.time()
    driver.start(lambda h: _report(h, f"{h.start - t0:.2f}-{h.end - t0:.2f} s", objects, synonyms,
                                   a.json))
    try:
        threading.Event().wait()  # until Ctrl-C
    except KeyboardInterrupt:
        pass
    finally:
        driver.close()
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
