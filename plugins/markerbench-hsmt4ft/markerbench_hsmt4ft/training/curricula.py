"""Named training curricula: stage lists with a strength schedule by epoch (no torch here,
so the command line can describe them without the training extra).

``flight-test`` moves from the easy generator's clean patches towards flight-test video;
``flight.py`` implements its augmentations. A stage switches on at epoch ``start`` at strength
1/ramp and grows linearly to full strength at ``start + ramp - 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

HARD_KINDS = ("edge", "l-junction", "t-junction", "stroke", "chessboard")


@dataclass(frozen=True)
class Stage:
    """One stage: the augmentations it switches on, from epoch ``start``, full at ``start + ramp - 1``."""

    name: str
    start: int
    ramp: int
    ops: tuple[str, ...]

    def strength(self, epoch: int) -> float:
        """0 before ``start``, then (epoch - start + 1) / ramp, capped at 1 (non-decreasing in epoch)."""
        if epoch < self.start:
            return 0.0
        return min(1.0, (epoch - self.start + 1) / max(self.ramp, 1))


# Per augmentation: the probability a non-clean sample gets it, and what full strength means.
OPS: dict[str, tuple[float, str]] = {
    "contrast": (0.35, "contrast about the patch mean x U(1 - 0.8 s, 1): down to 0.2x"),
    "gain_offset": (0.35, "grey gain U(1 - 0.3 s, 1 + 0.3 s), offset U(-0.15 s, 0.15 s)"),
    "light_gradient": (0.3, "white overlay ramping across the patch, opacity up to 0.6 s"),
    "glare": (0.25, "radial bloom + a exp(-r^2 / 2 w^2), a U(0, 0.6 s), w U(2, 10) px"),
    "gaussian_blur": (0.35, "Gaussian blur, sigma U(0, 3 s) px"),
    "motion_blur": (0.25, "linear motion blur, sigma along the motion U(0, 3 s) px (length sigma * sqrt 12)"),
    "gaussian_noise": (0.5, "Gaussian noise, sigma U(0, 30 s) grey levels of 255"),
    "salt_pepper": (0.1, "salt and pepper on U(0, 2 s) % of the pixels"),
    "hard_negatives": (0.5, "share s * 0.5 of the negatives replaced by " + ", ".join(HARD_KINDS)),
    "bayer": (0.3, "tint (R, B gains 1 +- 0.3 s) -> RGGB mosaic -> noise -> bilinear demosaic -> grey"),
    "jpeg": (0.3, "JPEG (libjpeg, 8-bit) quality U(100 - 80 s, 100), random 8x8 block phase"),
    "perspective": (0.5, "tilt U(0, 60 s) deg about a random in-plane axis, focal U(48, 120) px, any rotation"),
    "scale": (0.5, "isotropic scale, log-uniform in [1 - 0.35 s, 1 + 0.8 s]"),
}


@dataclass(frozen=True)
class NamedCurriculum:
    """A named stage list (``--curriculum NAME``); what the trainer, the checkpoint and export record."""

    name: str
    stages: tuple[Stage, ...]
    clean_share: float
    ops: dict[str, tuple[float, str]] = field(default_factory=lambda: dict(OPS))

    def strengths(self, epoch: int) -> dict[str, float]:
        """{augmentation: strength in [0, 1]} at ``epoch``."""
        return {op: st.strength(epoch) for st in self.stages for op in st.ops}

    def full(self) -> dict[str, float]:
        """Every augmentation at full strength (the augmented validation set)."""
        return {op: 1.0 for st in self.stages for op in st.ops}

    def stage(self, epoch: int) -> str:
        """The name of the latest stage switched on by ``epoch`` ("easy" before the first)."""
        name = "easy"
        for st in sorted(self.stages, key=lambda s: s.start):
            if epoch >= st.start:
                name = st.name
        return name

    def describe(self) -> str:
        """One line: the name, the clean share and each stage's epochs."""
        parts = [f"{s.name} from epoch {s.start} (full at {s.start + s.ramp - 1})" for s in self.stages]
        return f"{self.name} ({self.clean_share:.0%} of samples clean; {', '.join(parts)})"

    def record(self) -> dict[str, Any]:
        """JSON-able description written into checkpoints and the exported manifest."""
        return {"name": self.name, "clean_share": self.clean_share,
                "stages": [{"name": s.name, "start": s.start, "full_at": s.start + s.ramp - 1, "ops": list(s.ops)}
                           for s in self.stages],
                "ops": {k: {"p": p, "at_full_strength": text} for k, (p, text) in self.ops.items()},
                "strength": "0 before a stage's start, (epoch - start + 1) / ramp after, capped at 1"}


FLIGHT_TEST = NamedCurriculum(
    "flight-test",
    stages=(
        Stage("photometric", 1, 4, ("contrast", "gain_offset", "light_gradient")),
        Stage("blur", 2, 8, ("gaussian_blur", "motion_blur")),
        Stage("glare", 4, 4, ("glare",)),
        Stage("noise", 5, 8, ("gaussian_noise", "salt_pepper")),
        Stage("hard-negatives", 6, 4, ("hard_negatives",)),
        Stage("sensor", 8, 6, ("bayer", "jpeg")),
        Stage("geometry", 10, 8, ("perspective", "scale")),
    ),
    clean_share=0.2,
)
NAMED = {FLIGHT_TEST.name: FLIGHT_TEST}
FORMS = "none, auto, " + ", ".join(NAMED) + " or three ascending epochs E1,E2,E3"




def check_curriculum_text(text: str) -> str:
    """The ``--curriculum`` text, lower-cased, if it has one of the accepted forms; else ValueError."""
    key = text.strip().lower()
    if key in ("none", "auto") or key in NAMED:
        return key
    try:
        parts = [int(p) for p in key.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3 or any(p < 0 for p in parts) or parts != sorted(parts):
        raise ValueError(f"curriculum {text!r}: expected {FORMS}")
    return key

