"""`placemate bench speech`: every recogniser, side by side, on the same sets.

Two sets, reporting parts only (tuning happened on the other parts; docs/speech.md):
- synthesised: placing sentences and unrelated ones spoken by every English espeak-ng voice
  at three speeds, pink noise at 10 to 30 dB SNR (`synth.evaluation_set("reporting")`);
- real: the recordings in tests/data/audio whose part in `clips.tsv` is `reporting`
  (single direction words, yes, no; words outside the vocabulary, unrelated sentences,
  background noise).

Each clip is streamed frame by frame through the recogniser, as a microphone would deliver
it, then parsed; an answer the recogniser is not sure of is dropped (as the speech process
does). Per recogniser:
- accuracy: the expression (answer and set of references) equals the expected one;
- yes/no: share of sentences with an answer whose answer is right, and how often a "no"
  (or no answer) became a "yes";
- unrelated: how often speech outside the vocabulary (or noise) gives an answer or a
  reference;
- latency: from the utterance's last audio frame to its expression parsed and encoded;
  speech end to expression adds the endpointer's wait for silence (synthesised set: the
  speech ends at its last sound louder than 2% of its peak, which espeak-ng follows with
  0.2-0.5 s of silence of its own, then the set's 0.3 s of noise). From the speech's end
  on (real clips: throughout) the frames come at the pace of real time, as from a
  microphone, so that a recogniser that decodes while the endpointer waits (Whisper) has
  that time. Wall-clock figures move with whatever else the machine runs; the process's
  CPU time over the same span (every thread) and the endpointer's wait (audio time) do
  not, so they are printed too.
The recognisers are loaded once each, before measuring; the targets are checked for the
default (the `wav` driver's), the others are its baselines in the same run, and so are
Whisper decoding each utterance only once it has ended (`whisper-at-end`) and Whisper on
utterances cut by pocketsphinx's endpointer (`whisper-pocketsphinx-endpointer`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from placemate.runtime.messages import Expression

OBJECTS = ("bowl", "fork", "spoon", "cup")
SYNONYMS = {"box": "robot"}
SENTENCES = 120
UNRELATED = 10
REAL_AUDIO = Path(__file__).resolve().parents[2] / "tests" / "data" / "audio"
TARGETS = {"real_commands": 0.90, "real_unrelated": 1 / 40, "synth_accuracy": 0.90,
           "synth_yes_no": 0.97, "p50_ms": 250.0, "p99_ms": 600.0}


@dataclass(frozen=True)
class Clip:
    name: str
    audio: np.ndarray
    expected: Expression  # no answer and no reference: must give nothing
    speech_end: float | None  # s from the clip's start to the last sound, when known


def real_clips(part: str, objects: tuple[str, ...] = OBJECTS) -> list[Clip]:
    """The real recordings of one part of `clips.tsv`, with the expression each must give."""
    from placemate.drivers.speech.recognizer import read_wav
    from placemate.processes.speech.parser import parse

    out = []
    for line in (REAL_AUDIO / "clips.tsv").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, said, kind, clip_part = line.split("\t")
        if clip_part != part:
            continue
        expected = parse(said, objects) if kind == "command" else Expression(said, None, ())
        out.append(Clip(name, read_wav(REAL_AUDIO / name), expected, None))
    return out


def synth_clips(part: str) -> list[Clip]:
    from placemate.drivers.speech.synth import evaluation_set

    return [Clip(f"{s.voice}/{s.speed}/{s.snr_db:.0f}dB: {s.text}", s.audio, s.expected, s.speech_end)
            for s in evaluation_set(part, SENTENCES, OBJECTS, UNRELATED)]


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def evaluate(clips: list[Clip], recognizer: Any) -> dict[str, Any]:
    from placemate.processes.speech.main import sure_of_answer
    from placemate.processes.speech.parser import parse
    from placemate.runtime.messages import Header, encode

    latencies: list[float] = []
    cpu: list[float] = []  # the process's CPU time for the same span (every thread)
    waits: list[float] = []  # audio from the speech's end until the endpointer closed it
    speech_to_expr: list[float] = []
    right = commands = answers = answers_right = false_yes = false_no = 0
    unrelated = through = unsure = 0
    misses: list[str] = []
    for c in clips:
        stream = recognizer.stream()
        n = stream.frame_samples
        pcm = c.audio.astype("<i2")
        affirm: bool | None = None
        refs: set[Any] = set()
        heard: list[str] = []
        paced_after = c.speech_end if c.speech_end is not None else 0.0
        origin: float | None = None  # wall-clock time of the clip's start, once paced
        for i in range(0, len(pcm), n):
            frame = pcm[i : i + n].tobytes()
            if origin is None and (i + n) / 16000.0 > paced_after:
                origin = time.perf_counter() - i / 16000.0
            if origin is not None:  # the frame is all there at its last sample's time
                time.sleep(max(0.0, origin + min(len(pcm), i + n) / 16000.0 - time.perf_counter()))
            t0, c0 = time.perf_counter(), time.process_time()
            h = stream.push(frame) if len(frame) == 2 * n else None
            if h is None and i + n >= len(pcm):
                h = stream.close(b"" if len(frame) == 2 * n else frame)
            if h is None:
                continue
            heard.append(h.text + (f" ({h.rejected})" if h.rejected else ""))
            if h.rejected:
                continue
            expr = parse(h.text, OBJECTS, SYNONYMS)
            if not sure_of_answer(expr, h, OBJECTS, SYNONYMS):
                unsure += 1
                heard[-1] += " (unsure answer)"
                continue
            encode(expr, Header(time.time(), "speech", 0))
            t1 = time.perf_counter()
            done = t1 - t0
            cpu.append(time.process_time() - c0)
            affirm = expr.affirm if expr.affirm is not None else affirm
            refs.update(expr.refs)
            latencies.append(done)
            if c.speech_end is not None:
                heard_at = min(len(pcm), i + n) / 16000.0
                waits.append(max(0.0, heard_at - c.speech_end))
                # (an utterance closed before the clip's speech ended, the first of two:
                # the decode alone)
                speech_to_expr.append(done if origin is None else t1 - origin - c.speech_end)
        e = c.expected
        false_yes += affirm is True and e.affirm is not True
        false_no += affirm is False and e.affirm is not False
        if e.affirm is None and not e.refs:
            unrelated += 1
            if affirm is not None or refs:
                through += 1
                misses.append(f"{c.name} -> {' | '.join(heard)}")
            continue
        ok = affirm == e.affirm and refs == set(e.refs)
        commands += 1
        right += ok
        if e.affirm is not None:
            answers += 1
            answers_right += affirm == e.affirm
        if not ok:
            misses.append(f"{c.name} -> {' | '.join(heard) or '(nothing)'}")
    return {
        "right": right, "commands": commands, "accuracy": right / commands if commands else 0.0,
        "answers_right": answers_right, "answers": answers,
        "yes_no": answers_right / answers if answers else float("nan"),
        "false_yes": false_yes, "false_no": false_no, "through": through, "unrelated": unrelated, "unsure": unsure,
        "latency_p50_ms": 1000 * _pct(latencies, 50), "latency_p99_ms": 1000 * _pct(latencies, 99),
        "cpu_p50_ms": 1000 * _pct(cpu, 50), "cpu_p99_ms": 1000 * _pct(cpu, 99),
        "endpointer_wait_p50_ms": 1000 * _pct(waits, 50),
        "speech_end_p50_ms": 1000 * _pct(speech_to_expr, 50),
        "speech_end_p99_ms": 1000 * _pct(speech_to_expr, 99),
        "misses": misses,
    }


def recognizers(cache: Path, names: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Every recogniser (or those named), built as the `wav` driver builds it by default."""
    from placemate.drivers.speech import RECOGNIZERS, WavSpeechConfig, make_recognizer

    out: dict[str, Any] = {}
    for name in names or RECOGNIZERS:
        t0 = time.perf_counter()
        out[name] = make_recognizer(WavSpeechConfig(path=".", recognizer=name), OBJECTS, SYNONYMS, cache)
        print(f"{name}: loaded in {time.perf_counter() - t0:.2f} s")
        if name == "whisper":  # the latency baselines
            # each utterance decoded once it has closed (no decode ahead, no early close)
            at_end = make_recognizer(WavSpeechConfig(path=".", recognizer=name), OBJECTS, SYNONYMS, cache)
            at_end.speculative = False
            out["whisper-at-end"] = at_end
            # the utterances cut by pocketsphinx's endpointer (the previous default)
            out["whisper-pocketsphinx-endpointer"] = make_recognizer(
                WavSpeechConfig(path=".", recognizer=name, endpointer="pocketsphinx"), OBJECTS, SYNONYMS, cache)
    return out


def _line(name: str, r: dict[str, Any], real: dict[str, Any]) -> str:
    return (f"| {name} | {real['right']}/{real['commands']} | {real['through']}/{real['unrelated']} "
            f"| {real['false_yes']} / {real['false_no']} | {r['right']}/{r['commands']} ({r['accuracy']:.1%}) "
            f"| {r['answers_right']}/{r['answers']} | {r['false_yes']} / {r['false_no']} "
            f"| {r['through']}/{r['unrelated']} | {r['latency_p50_ms']:.0f} / {r['latency_p99_ms']:.0f} "
            f"| {r['speech_end_p50_ms']:.0f} / {r['speech_end_p99_ms']:.0f} "
            f"| {r['cpu_p50_ms']:.0f} / {r['cpu_p99_ms']:.0f} | {r['endpointer_wait_p50_ms']:.0f} |")


def bench(part: str = "reporting", names: tuple[str, ...] | None = None) -> dict[str, Any]:
    t0 = time.perf_counter()
    synth = synth_clips(part)
    real = real_clips(part)
    print(f"{part} part: {len(synth)} synthesised utterances ({SENTENCES} placing, {UNRELATED} "
          f"unrelated) made in {time.perf_counter() - t0:.1f} s; {len(real)} real clips")
    results: dict[str, Any] = {}
    with TemporaryDirectory() as tmp:
        for name, rec in recognizers(Path(tmp), names).items():
            t0 = time.perf_counter()
            results[name] = {"synth": evaluate(synth, rec), "real": evaluate(real, rec)}
            print(f"{name}: measured in {time.perf_counter() - t0:.0f} s")
    print("| recognizer | real commands right | real unrelated/noise giving an expression "
          "| real false yes / no | synth accuracy | synth yes/no right | synth false yes / no "
          "| synth unrelated giving an expression | latency after the last audio p50 / p99 ms "
          "| speech end to expression p50 / p99 ms | CPU after the last audio p50 / p99 ms "
          "| endpointer wait p50 ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        print(_line(name, r["synth"], r["real"]))
    for name, r in results.items():
        for where in ("real", "synth"):
            for m in r[where]["misses"]:
                print(f"  {name} {where} miss: {m}")
    from placemate.drivers.speech import WavSpeechConfig

    default = WavSpeechConfig(path=".").recognizer
    if default not in results:
        return _json(results)
    best = results[default]
    checks = {
        "real commands >= 90%": best["real"]["accuracy"] >= TARGETS["real_commands"],
        "real unrelated <= 1 in 40": best["real"]["through"] / max(1, best["real"]["unrelated"])
        <= TARGETS["real_unrelated"],
        "no real false yes/no": best["real"]["false_yes"] + best["real"]["false_no"] == 0,
        "synth accuracy >= 90%": best["synth"]["accuracy"] >= TARGETS["synth_accuracy"],
        "synth yes/no >= 97%": best["synth"]["yes_no"] >= TARGETS["synth_yes_no"],
        "no synth \"no\" heard as \"yes\"": best["synth"]["false_yes"] == 0,
        "speech end to expression p50 <= 250 ms": best["synth"]["speech_end_p50_ms"] <= TARGETS["p50_ms"],
        "speech end to expression p99 <= 600 ms": best["synth"]["speech_end_p99_ms"] <= TARGETS["p99_ms"],
    }
    for what, ok in checks.items():
        print(f"{default} (the default) target {what}: {'met' if ok else 'MISSED'}")
    return _json(results)


def _json(results: dict[str, Any]) -> dict[str, Any]:
    return {"speech": {name: {where: {k: (round(v, 4) if isinstance(v, float) else v)
                                      for k, v in r[where].items() if k != "misses"}
                              for where in ("synth", "real")}
                       for name, r in results.items()}}
