"""One valid example of every wire message, for round-trip and bus tests."""

from __future__ import annotations

import numpy as np

from placemate.runtime.messages import (
    Action,
    ArmCommand,
    ArmRecover,
    ArmState,
    Belief,
    CameraImage,
    Expression,
    Goal,
    Pointing,
    Ref,
    Scenario,
    Scene,
    SceneObject,
    Skeleton,
    TrialControl,
    TrialEvent,
    Utterance,
)


def belief() -> Belief:
    p = np.full((9, 15), 1 / 135, dtype="<f4")
    return Belief(trial=1, step=2, shape=(9, 15), probs=p.tobytes(), argmax=(0, 0),
                  p_max=float(p.max()), entropy=float(np.log(135)), confusion=119, committed=True)


SAMPLES = [
    Skeleton(user=1, joints={"head": (2.0, 0.1, 0.5), "right_hand": (1.6, -0.3, 0.1)},
             confidence={"head": 1.0, "right_hand": 0.8}),
    Pointing(arm="right", origin=(0.9, 0.5, 0.4), target=(0.4, 0.7), confidence=0.9),
    CameraImage(width=640, height=480, jpeg=b"\xff\xd8\xff\xd9"),  # a JPEG's start and end markers
    Utterance(text="to the left of the bowl", confidence=0.8, start=10.0, end=11.5),
    Expression(text="to the left of the bowl and near the cup", affirm=None,
               refs=(Ref("left", "bowl"), Ref("near", "cup"))),
    Expression(text="yes", affirm=True, refs=()),
    Scene(size=(1.135, 1.88), grid=(9, 15),
          objects=(SceneObject("bowl", (0.3, 0.45)), SceneObject("cup", (0.25, 1.6))), held="box"),
    belief(),
    Action(trial=1, step=2, kind="hover", cell=(3, 4), xy=(0.44, 0.56), question="Here?"),
    Action(trial=1, step=0, kind="wait", cell=None, xy=None, question=None),
    Action(trial=1, step=3, kind="hover", cell=(3, 8), xy=(0.44, 1.07), question="Should I put the box here?",
           say="I can't reach there; the nearest I can reach is here.", unreachable=(6, 8)),
    Action(trial=1, step=30, kind="home", cell=None, xy=None, question=None,
           say="I could not find where you want the box; I am taking it back."),
    ArmCommand(id=7, kind="place", xy=(0.5, 0.9)),
    ArmCommand(id=8, kind="home", xy=None),
    ArmState(joints={"left_s0": 0.1, "left_e1": 1.2}, ee=(0.5, 0.9, 0.2), holding=True,
             busy=False, last_id=7, last_ok=True, error=None, target=(0.5, 0.88), placed=(0.51, 0.9)),
    ArmState(joints={"fr3_joint1": 0.1}, ee=(0.3, 0.4, 0.2), holding=True, busy=False, last_id=9, last_ok=False,
             error="fault: NetworkException: libfranka: UDP receive: Timeout",
             fault="NetworkException: libfranka: UDP receive: Timeout", recover_id=2),
    ArmRecover(id=2),
    TrialControl(cmd="start", trial=3, config="GYR-HF", task="complex",
                 scenario=Scenario(goals=(Goal((0.4, 0.6), 0), Goal((0.7, 1.2), 4)), seed=11,
                                   person={"p_point": 0.9})),
    TrialControl(cmd="stop", trial=3, config="G", task="simple", scenario=None),
    TrialEvent(trial=3, kind="placed", step=6, xy=(0.7, 1.21), duration=8.5),
    TrialEvent(trial=4, kind="placed", step=4, xy=(0.44, 1.07), duration=5.0, reason="nearest_reachable"),
    TrialEvent(trial=5, kind="aborted", step=30, xy=None, duration=40.0, reason="max_steps"),
]
