"""`placemate bench speech`: how fast and how well speech becomes expressions.

A synthesised set (espeak-ng, several US voices and speeds, sox noise at 15..30 dB SNR) is
streamed frame by frame through the recogniser, as a microphone would deliver it. Per
utterance up to 3 s long:
- latency: from the arrival of the utterance's last audio frame (the clip's end, or the
  frame on which the endpointer saw the speech end) to its expression parsed and encoded
  for the wire;
- speech end to expression: from the last spoken sound to the same point, so including
  the endpointer's wait for silence (`vad_window`) in continuous audio;
- real-time factor: CPU seconds of recognition per second of audio;
- accuracy: the expression (answer and set of references) equals the one the sentence was
  built from; and how often unrelated speech gives an expression.
Baseline, same run, on a subset: pocketsphinx with its full bundled US English language
model and dictionary, decoding each whole clip after it ends (how a generic offline
recogniser would be used), then the same parser.
"""

from __future__ import annotations

import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

OBJECTS = ("bowl", "fork", "spoon", "cup")
SENTENCES = 120
UNRELATED = 20
BASELINE_SENTENCES = 30
MAX_UTTERANCE_S = 3.0
# An utterance's span also holds the audio before its speech (the pre-roll, from the clip's
# start here) and the endpointer's slack: 1.2 s, fixed so that the set of utterances measured
# does not change with the recogniser's pre-roll.
SPAN_ALLOWANCE_S = 1.2
TARGET_P50_MS = 150.0
TARGET_ACCURACY = 0.90


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def _matches(affirm: bool | None, refs: set[Any], expected: Any) -> bool:
    return affirm == expected.affirm and refs == set(expected.refs)


def run_ours(samples: list[Any], recognizer: Any) -> dict[str, Any]:
    from placemate.processes.speech.parser import parse
    from placemate.runtime.messages import Header, encode

    latencies: list[float] = []
    speech_to_expr: list[float] = []
    correct = total = false_expr = unrelated = 0
    cpu = audio = 0.0
    for s in samples:
        stream = recognizer.stream()
        n = stream.frame_samples
        pcm = s.audio.astype("<i2")
        speech_end = (len(pcm) / 16000.0) - 0.3  # synth pads 0.3 s of noise after the speech
        affirm: bool | None = None
        refs: set[Any] = set()
        c0 = time.process_time()
        for i in range(0, len(pcm), n):
            frame = pcm[i : i + n].tobytes()
            t0 = time.perf_counter()
            last = i + n >= len(pcm)
            h = stream.push(frame) if len(frame) == 2 * n else None
            if h is None and last:
                h = stream.close(b"" if len(frame) == 2 * n else frame)
            if h is None:
                continue
            expr = parse(h.text, OBJECTS) if h.accepted else None
            if expr is not None:
                encode(expr, Header(time.time(), "speech", 0))
                affirm = expr.affirm if expr.affirm is not None else affirm
                refs.update(expr.refs)
            done = time.perf_counter() - t0
            if h.end - h.start <= MAX_UTTERANCE_S + SPAN_ALLOWANCE_S:
                latencies.append(done)
                heard_at = min(len(pcm), i + n) / 16000.0
                speech_to_expr.append(max(0.0, heard_at - speech_end) + done)
        cpu += time.process_time() - c0
        audio += len(pcm) / 16000.0
        if s.expected.affirm is None and not s.expected.refs:
            unrelated += 1
            false_expr += affirm is not None or bool(refs)
        else:
            total += 1
            correct += _matches(affirm, refs, s.expected)
    return {
        "latency_p50_ms": 1000 * _pct(latencies, 50),
        "latency_p99_ms": 1000 * _pct(latencies, 99),
        "speech_end_to_expression_p50_ms": 1000 * _pct(speech_to_expr, 50),
        "speech_end_to_expression_p99_ms": 1000 * _pct(speech_to_expr, 99),
        "rtf": cpu / audio if audio else float("nan"),
        "accuracy": correct / total if total else float("nan"),
        "false_expression_rate": false_expr / unrelated if unrelated else float("nan"),
        "utterances": len(latencies),
    }


def run_baseline(samples: list[Any]) -> dict[str, Any]:
    import os

    import pocketsphinx

    from placemate.processes.speech.parser import parse

    model = pocketsphinx.get_model_path()
    decoder = pocketsphinx.Decoder(
        hmm=os.path.join(model, "en-us", "en-us"),
        lm=os.path.join(model, "en-us", "en-us.lm.bin"),
        dict=os.path.join(model, "en-us", "cmudict-en-us.dict"),
        loglevel="FATAL",
    )
    latencies: list[float] = []
    correct = 0
    cpu = audio = 0.0
    for s in samples:
        pcm = s.audio.astype("<i2").tobytes()
        c0, t0 = time.process_time(), time.perf_counter()
        decoder.start_utt()
        decoder.process_raw(pcm, full_utt=True)
        decoder.end_utt()
        hyp = decoder.hyp()
        e = parse(hyp.hypstr if hyp is not None else "", OBJECTS)
        latencies.append(time.perf_counter() - t0)
        cpu += time.process_time() - c0
        audio += len(pcm) / 32000.0
        correct += _matches(e.affirm, set(e.refs), s.expected)
    return {
        "latency_p50_ms": 1000 * _pct(latencies, 50),
        "latency_p99_ms": 1000 * _pct(latencies, 99),
        "rtf": cpu / audio,
        "accuracy": correct / len(samples),
    }


def bench() -> dict[str, Any]:
    from placemate.drivers.speech.recognizer import Recognizer, RecognizerConfig
    from placemate.drivers.speech.synth import synthesized_set

    t0 = time.perf_counter()
    samples = synthesized_set(SENTENCES, OBJECTS, seed=21, snr_db=(30.0, 25.0, 20.0, 15.0),
                              unrelated=UNRELATED)
    print(f"synthesised {len(samples)} utterances ({SENTENCES} placing sentences, {UNRELATED} "
          f"unrelated) in {time.perf_counter() - t0:.1f} s")
    with TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        recognizer = Recognizer(OBJECTS, {"box": "robot"}, RecognizerConfig(), Path(tmp))
        print(f"vocabulary {len(recognizer.vocabulary)} words; "
              f"language model built in {time.perf_counter() - t0:.2f} s")
        ours = run_ours(samples, recognizer)
    print(f"ours: latency p50 {ours['latency_p50_ms']:.1f} ms, p99 {ours['latency_p99_ms']:.1f} ms "
          f"(target p50 <= {TARGET_P50_MS:.0f} ms) over {ours['utterances']} utterances <= "
          f"{MAX_UTTERANCE_S:.0f} s; from the last spoken sound (endpointer wait included) p50 "
          f"{ours['speech_end_to_expression_p50_ms']:.0f} ms, p99 "
          f"{ours['speech_end_to_expression_p99_ms']:.0f} ms")
    print(f"ours: real-time factor {ours['rtf']:.3f}; accuracy {ours['accuracy']:.1%} (target >= "
          f"{TARGET_ACCURACY:.0%}); unrelated speech giving an expression "
          f"{ours['false_expression_rate']:.1%}")
    subset = [s for s in samples if s.expected.affirm is not None or s.expected.refs]
    base = run_baseline(subset[:BASELINE_SENTENCES])
    print(f"baseline (full US English LM, decode after the clip ends), {BASELINE_SENTENCES} "
          f"sentences: latency p50 {base['latency_p50_ms']:.1f} ms, p99 {base['latency_p99_ms']:.1f} ms, "
          f"real-time factor {base['rtf']:.3f}, accuracy {base['accuracy']:.1%}")
    print(f"ratio baseline / ours: latency p50 x{base['latency_p50_ms'] / ours['latency_p50_ms']:.1f}, "
          f"real-time factor x{base['rtf'] / ours['rtf']:.1f}")
    return {
        "speech": {
            "latency_p50_ms": round(ours["latency_p50_ms"], 2),
            "latency_p99_ms": round(ours["latency_p99_ms"], 2),
            "rtf": round(ours["rtf"], 4),
            "accuracy": round(ours["accuracy"], 4),
            "speech_end_to_expression_p50_ms": round(ours["speech_end_to_expression_p50_ms"], 1),
            "false_expression_rate": round(ours["false_expression_rate"], 4),
            "utterances": ours["utterances"],
            "baseline": {k: round(v, 4) for k, v in base.items()},
        }
    }
