"""The speech process: utterances in (from a driver), `speech/utterance` and
`language/expression` out for each one (docs/speech.md).

Object names come from the deploy file's scene and then from `scene` messages; the held
object's name (and "it"'s position) is the attentive reference `robot`. An utterance the
recogniser judged outside the vocabulary is published as an utterance but gives no
expression; so does one holding a yes or a no the recogniser is not sure of (counted as
`unsure`: a misheard "yes" is the worst error, and the robot may ask again). What the robot
says (`planner/action` `say`, then its `question`) is spoken with espeak-ng (`voice =
"device" | "files" | "off"`); anything heard while the robot speaks is its own voice and is
dropped.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from placemate.drivers.speech import (
    Heard,
    MicSpeechConfig,
    SimSpeechConfig,
    TextSpeechConfig,
    WavSpeechConfig,
)
from placemate.processes.speech.parser import parse
from placemate.runtime.config import ConfigError
from placemate.runtime.messages import (
    ROBOT_REF,
    Action,
    Expression,
    Header,
    Scene,
    TrialControl,
    Utterance,
)
from placemate.runtime.node import Node
from placemate.runtime.process import Context, ProcessSpec, Stop

VOICES = ("device", "files", "off")


@dataclass(frozen=True)
class SpeechOptions:
    voice: str = "off"  # the robot's questions: "device" (speakers), "files" (WAVs), "off"
    voice_name: str = "en-us"  # espeak-ng voice of the robot
    voice_speed: int = 160  # words per minute
    synonyms: Mapping[str, str] = field(default_factory=dict)  # spoken name -> scene object
    # who may tell the speech process the scene and the robot's actions (empty: anyone)
    planner_sources: tuple[str, ...] = ("planner",)

    def __post_init__(self) -> None:
        if self.voice not in VOICES:
            raise ValueError(f"voice: must be one of {', '.join(VOICES)}; got {self.voice!r}")
        if not 80 <= self.voice_speed <= 450:
            raise ValueError(f"voice_speed: must be within 80 .. 450; got {self.voice_speed}")
        for spoken, name in self.synonyms.items():
            if not spoken.strip() or not isinstance(name, str) or not name.strip():
                raise ValueError(f"synonyms.{spoken}: needs a spoken name and an object name")


def sure_of_answer(expression: Expression, h: Heard | Any, objects: Sequence[str],
                   synonyms: Mapping[str, str]) -> bool:
    """False when `expression` holds a yes or a no the recogniser is not sure of: too low a
    score, or a second recogniser that heard the opposite answer in the same audio (one
    that heard no answer does not object: it misses short answers more often than it
    turns them round)."""
    if expression.affirm is None:
        return True
    if not h.answer_ok:
        return False
    second = parse(h.check[:4096], objects, synonyms).affirm if h.check else None
    return second is None or second == expression.affirm


class Listener:
    """Per utterance, on the node's loop: parse and publish; keeps the scene's names."""

    def __init__(self, node: Node, objects: tuple[str, ...], held: str,
                 synonyms: Mapping[str, str], own_voice: Any = None) -> None:
        self.node = node
        self.user_synonyms = dict(synonyms)
        self.own_voice = own_voice
        self.counts: Counter[str] = Counter()
        self.latencies: list[float] = []  # s from the utterance's audio end to publishing
        self.set_scene(objects, held)

    def set_scene(self, objects: tuple[str, ...], held: str) -> None:
        self.objects = objects
        # "left of the box" is relative to the held object: the attentive reference
        self.synonyms = {held: ROBOT_REF, **self.user_synonyms} if held else dict(self.user_synonyms)

    def on_heard(self, h: Heard) -> None:
        if self.own_voice is not None and self.own_voice.speaking(h.start, h.end):
            self.counts["own_voice"] += 1
            return
        start = min(h.start, h.end)
        self.node.publish(Utterance(text=h.text[:4096], confidence=min(1.0, max(0.0, h.confidence)),
                                    start=start, end=max(h.start, h.end)))
        self.counts["utterances"] += 1
        if h.rejected:
            self.counts["rejected"] += 1
            return
        expression = parse(h.text[:4096], self.objects, self.synonyms)
        if not sure_of_answer(expression, h, self.objects, self.synonyms):
            self.counts["unsure"] += 1
            return
        self.node.publish(expression)
        self.counts["expressions"] += 1
        self.latencies.append(time.monotonic() - h.audio_end)
        del self.latencies[:-1000]

    def stats(self) -> dict[str, Any]:
        lat = sorted(self.latencies)
        p50 = lat[len(lat) // 2] * 1000 if lat else None
        spoken = self.own_voice.spoken if self.own_voice is not None else 0
        return {**self.counts, "latency_p50_ms": p50, "objects": list(self.objects),
                "voice_spoken": spoken}


def start(ctx: Context) -> Stop | None:
    from placemate.drivers.speech import PersonDriven, SceneInfo, make_speech

    scene = ctx.deploy.scene
    objects = tuple(o.name for o in scene.objects)
    opts: SpeechOptions = ctx.options
    voice = None
    if opts.voice != "off":
        from placemate.drivers.speech.voice import Voice

        voice = Voice(opts.voice, ctx.run_dir / "voice", opts.voice_name, opts.voice_speed, ctx.log)
    listener = Listener(ctx.node, objects, scene.held, opts.synonyms, voice)
    info = SceneInfo(objects={o.name: o.xy for o in scene.objects}, table=ctx.deploy.table,
                     synonyms={scene.held: ROBOT_REF, **opts.synonyms})
    try:
        driver: Any = make_speech(ctx.driver, info, ctx.run_dir / "speech-cache", ctx.log)
    except ValueError as e:
        key, _, reason = str(e).partition(": ")
        raise ConfigError(f"processes.{ctx.name}.{key}", reason or str(e)) from None

    def on_scene(msg: Scene, _h: Header) -> None:
        names = tuple(o.name for o in msg.objects)
        if names != listener.objects:
            ctx.log.info("scene objects: %s", ", ".join(names))
            driver.set_objects(names)
        listener.set_scene(names, msg.held)

    def on_action(msg: Action, _h: Header) -> None:
        # what the robot says first (it cannot reach there, it gives up), then its question
        words = " ".join(w for w in (msg.say, msg.question) if w)
        if voice is not None and words:
            voice.say(words, f"trial{msg.trial}-step{msg.step}")
        if isinstance(driver, PersonDriven):
            driver.on_action(msg)

    ctx.node.subscribe(Scene, on_scene, sources=opts.planner_sources)
    ctx.node.subscribe(Action, on_action, sources=opts.planner_sources)
    if isinstance(driver, PersonDriven):
        ctx.node.subscribe(TrialControl, lambda msg, _h: driver.on_trial(msg))
    ctx.node.serve_stats(listener.stats)
    driver.start(lambda h: ctx.node.post(lambda: listener.on_heard(h)))

    def stop() -> None:
        driver.close()
        if voice is not None:
            voice.close()
        ctx.log.info("heard %d utterances, %d expressions, %d rejected, %d unsure answers, "
                     "%d own voice", listener.counts["utterances"], listener.counts["expressions"],
                     listener.counts["rejected"], listener.counts["unsure"],
                     listener.counts["own_voice"])

    return stop


SPEC = ProcessSpec(
    options=SpeechOptions,
    drivers={"sim": SimSpeechConfig, "text": TextSpeechConfig, "wav": WavSpeechConfig,
             "mic": MicSpeechConfig},
    start=start,
)
