"""Text-like condition labels for procedural clips, in the style of HumanML3D captions
("a person walks forward quickly and turns left").

A label describes a clip's segments in order (standing filler is left out, a stand between two
locomotion segments reads as "stops"); the wording is varied with the clip's random generator, so
the same clip spec and seed always give the same label.
"""

from __future__ import annotations

import numpy as np

SUBJECTS = ("a person", "someone", "a man", "a woman", "the person", "a human", "a figure")
NUMBERS = {1: "once", 2: "twice", 3: "three times", 4: "four times", 5: "five times", 6: "six times",
           7: "seven times", 8: "eight times"}
COUNT_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}


def _side(side: int) -> str:
    return "left" if side == 0 else "right"


def _turn_words(turn: float) -> str:
    direction = "left" if turn > 0 else "right"
    if abs(turn) > 2.6:
        return "turns around"
    if abs(turn) < 0.9:
        return f"turns slightly to the {direction}"
    return f"turns {direction}"


def _locomotion(p: dict, rng: np.random.Generator) -> str:
    speed, direction = p.get("speed", 1.0), p.get("direction", 0.0)
    turn, curvature = p.get("turn", 0.0), p.get("curvature", 0.0)
    if p.get("style") == "run":
        verb = "jogs" if speed < 2.6 else rng.choice(["runs", "runs fast", "sprints"]) if speed > 3.0 else "runs"
        adverb = ""
    else:
        verb = "walks"
        adverb = "slowly" if speed < 0.8 else ("quickly" if speed > 1.1 else "")
        if speed < 0.8 and rng.random() < 0.4:
            verb, adverb = "strolls", ""
    if speed < 0.05:
        return _turn_words(turn) + rng.choice([" on the spot", " in place", ""])
    if np.cos(direction) < -0.7:
        text = f"{verb} backwards" if verb != "strolls" else "walks backwards"
    elif abs(np.sin(direction)) > 0.7:
        side = "left" if np.sin(direction) > 0 else "right"
        text = rng.choice([f"steps sideways to the {side}", f"side-steps to the {side}", f"shuffles to the {side}"])
        adverb = ""
    else:
        text = f"{verb} forward"
    if adverb:
        text += f" {adverb}"
    if abs(curvature) > 0.05:
        side = "left" if curvature > 0 else "right"
        text = text.replace(" forward", "") + (f" in a circle to the {side}" if abs(curvature) > 0.35
                                                  else f" along a curve to the {side}")
    if abs(turn) > 0.3:
        text += " and " + _turn_words(turn)
    return text


def _action(kind: str, p: dict, rng: np.random.Generator) -> str:
    if kind == "jump":
        n, d = p.get("count", 1), p.get("distance", 0.0)
        base = "jumps forward" if d > 0.05 else rng.choice(["jumps up and down", "jumps in place", "jumps straight up"])
        if p.get("height", 0.15) > 0.2:
            base = "jumps high" if d <= 0.05 else "leaps forward"
        return base + (f" {NUMBERS[n]}" if n > 1 else "")
    if kind == "hop":
        side = _side(p.get("side", 0))
        where = " forward" if p.get("distance", 0.0) > 0.05 else ""
        return rng.choice([f"hops{where} on the {side} leg", f"hops{where} on the {side} foot",
                           f"hops{where} on one leg"])
    if kind == "squat":
        n = p.get("count", 1)
        deep = "deep " if p.get("depth", 0.3) > 0.36 else ""
        if n == 1:
            return rng.choice([f"does a {deep}squat", "squats down and stands back up"])
        return f"does {COUNT_WORDS.get(n, str(n))} {deep}squats"
    if kind == "kick":
        side = _side(p.get("side", 1))
        high = "high " if p.get("height", 0.6) > 0.7 else ""
        if p.get("alternate") and p.get("count", 1) > 1:
            return f"kicks {high}{NUMBERS[p['count']]}, alternating legs"
        text = rng.choice([f"kicks {high}with the {side} leg", f"kicks {high}with the {side} foot"])
        return text + (f" {NUMBERS[p['count']]}" if p.get("count", 1) > 1 else "")
    if kind == "gesture":
        g, side, both = p.get("kind", "wave"), _side(p.get("side", 1)), p.get("both", False)
        if g == "wave":
            return "waves both hands" if both else rng.choice([f"waves with the {side} hand", f"waves {side} hand"])
        if g == "throw":
            return rng.choice([f"throws something with the {side} hand", f"throws a ball overhand with the {side} arm"])
        if g == "punch":
            n = p.get("count", 1)
            if both and n > 1:
                return rng.choice(["throws a series of punches", "punches forward with both fists, alternating",
                                   "shadow boxes, punching forward"])
            return f"punches forward with the {side} fist" + (f" {NUMBERS[n]}" if n > 1 else "")
        if g == "reach":
            where = {"forward": "forward", "up": "up high", "side": "out to the side", "forward_up": "up and forward",
                     "down": "down in front"}[p.get("target", "forward")]
            return f"reaches {where} with both hands" if both else f"reaches {where} with the {side} hand"
        raise ValueError(f"unknown gesture '{g}'")
    if kind == "dance":
        steps = {"step_touch": "stepping side to side", "march": "marching in place",
                 "rock": "rocking forward and back", "turn_step": "turning on the beat"}[p.get("steps", "march")]
        arms = {"pump": "pumping the arms", "clap": "clapping", "swing": "swinging the arms",
                "sway": "swaying the raised arms"}[p.get("arms", "swing")]
        tempo = " to a fast beat" if p.get("bpm", 110) > 120 else (" to a slow beat" if p.get("bpm", 110) < 95 else "")
        return f"dances{tempo}, {steps} and {arms}"
    if kind == "idle":
        return {"still": rng.choice(["stands still", "stands in place", "stands idle"]),
                "look_around": "stands and looks around",
                "shift_weight": "stands and shifts weight from one foot to the other",
                "stretch": "stretches both arms over the head"}[p.get("variant", "still")]
    raise ValueError(f"no label for segment kind '{kind}'")


def phrase(kind: str, params: dict, rng: np.random.Generator) -> str:
    """The verb phrase of one segment (no subject), e.g. "walks forward quickly and turns left"."""
    if kind == "locomotion":
        return _locomotion(params, rng)
    return _action(kind, params, rng)


def label(segments: list[dict], rng: np.random.Generator) -> str:
    """A caption of a clip from its segments (``{"kind", "params"}`` dicts in order)."""
    phrases = []
    moving_before = False
    for i, seg in enumerate(segments):
        kind = seg["kind"]
        if kind == "stand":
            later = any(s["kind"] == "locomotion" for s in segments[i + 1:])
            if moving_before and later:
                phrases.append("stops")
            continue
        if kind == "idle" and seg["params"].get("variant", "still") == "still" and phrases:
            continue
        phrases.append(phrase(kind, seg["params"], rng))
        moving_before = kind == "locomotion"
    if not phrases:
        phrases = ["stands still"]
    subject = str(rng.choice(SUBJECTS))
    if len(phrases) == 1:
        return f"{subject} {phrases[0]}"
    joiner = str(rng.choice([", then ", " and then ", ", and then "]))
    return f"{subject} " + ", ".join(phrases[:-1]) + joiner + phrases[-1]
