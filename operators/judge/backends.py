"""Task-completion backends: given a gated frame, answer yes/no with a one-sentence description.

- ``relevance`` (offline default): yes when the gate stays hot over several consecutive frames
  (hot: enough of the view in range matches, or the robot stands on ground seen as a match).
- ``sim-oracle`` (evaluation only): yes when enough pixels in range carry a target class label.
- ``llava-onevision``: transformers' LLaVA-OneVision from a local directory (``model_path``); see
  ``llava_inputs`` for how it runs without torchvision.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .gate import GateResult
from .ground import Standing


@dataclass
class Answer:
    done: bool
    description: str
    score: float


class RelevanceJudge:
    name = "relevance"

    def __init__(self, frames: int = 3, min_hot_fraction: float = 0.02, min_valid_fraction: float = 0.05,
                 beyond_margin: float = 0.02) -> None:
        self.frames = frames
        self.min_hot = min_hot_fraction
        self.min_valid = min_valid_fraction
        self.beyond_margin = beyond_margin     # used where the gate looked beyond its range (look_depth)
        self.history: deque[bool] = deque(maxlen=frames)

    def reset(self) -> None:
        self.history.clear()

    def judge(self, task: str, g: GateResult, rgb: np.ndarray, label_name: str | None,
              standing: Standing | None = None) -> Answer:
        """``standing``: the ground memory's view of the ground under the robot (judge/ground.py);
        standing on ground seen hot makes the frame hot too (a place is never in range)."""
        in_view = g.hot_fraction >= self.min_hot and g.valid_fraction >= self.min_valid and \
            not g.best_is_beyond(self.beyond_margin)
        on_it = standing is not None and standing.hot_now
        self.history.append(in_view or on_it)
        done = len(self.history) == self.frames and all(self.history)
        # the simulator's label at the peak is for the reader only (it never decides): said as such
        label = f" [sim label there: {label_name}]" if label_name else ""
        desc = (f"the best match at {g.peak_depth:.1f} m (pixel {g.peak_uv[0]},{g.peak_uv[1]}){label} matches "
                f"{task!r}: {g.hot_fraction:.0%} of the view in range scores above threshold, 98th percentile "
                f"{g.score:.2f}")
        if g.flat_fraction > 0:
            desc += f" ({g.flat_fraction:.0%} of the pixels above it left out: on the plane of the view, flat)"
        if standing is not None:
            desc += (f"; the ground under the robot: {standing.seen:.0%} seen, {standing.hot:.0%} of it "
                     f"a match{' (standing on it)' if on_it else ''}")
        desc += f", {sum(self.history)}/{self.frames} recent frames."
        return Answer(done, desc, g.score)


class SimOracleJudge:
    """Uses the simulator's labels: for evaluation only, never a default."""

    name = "sim-oracle"

    def __init__(self, min_pixels: int = 200) -> None:
        self.min_pixels = min_pixels

    def reset(self) -> None:
        pass

    def judge_labels(self, task: str, labels: np.ndarray, classes: list[str], depth: np.ndarray,
                     max_depth: float) -> Answer:
        from operators.sim.groundtruth import targets_for

        targets = set(targets_for(task))
        ids = [i for i, c in enumerate(classes) if c in targets]
        in_range = (depth > 0) & (depth <= max_depth)
        n = int((np.isin(labels, ids) & in_range).sum()) if ids else 0
        done = n >= self.min_pixels
        return Answer(done, f"{n} pixels of {', '.join(sorted(targets)) or 'no known target'} within {max_depth:.0f} m.",
                      float(n))


class LlavaOneVisionJudge:
    """Asks LLaVA-OneVision (transformers) whether the image shows the task done."""

    name = "llava-onevision"
    PROMPT = ("You are the task judge of a mobile robot. Task: \"{task}\". Look at the image. "
              "Answer 'yes' or 'no' first: is the task accomplished here (the target is clearly visible and close)? "
              "Then describe what you see in one sentence.")

    def __init__(self, model_path: str, device: str = "cpu", max_new_tokens: int = 40, model=None, processor=None) -> None:
        if model is None or processor is None:
            from .llava_inputs import load_llava

            model, processor = load_llava(model_path, device)
        self.model, self.processor = model, processor
        self.device = device
        self.max_new_tokens = max_new_tokens

    def reset(self) -> None:
        pass

    def prompt(self, task: str) -> str:
        """The chat text sent with the image (one image placeholder, expanded when encoding)."""
        conversation = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": self.PROMPT.format(task=task)}]}]
        return self.processor.apply_chat_template(conversation, add_generation_prompt=True)

    def build_inputs(self, task: str, rgb: np.ndarray):
        return self.processor(images=rgb, text=self.prompt(task), return_tensors="pt").to(self.device)

    def judge(self, task: str, g: GateResult, rgb: np.ndarray, label_name: str | None,
              standing: Standing | None = None) -> Answer:   # the model looks at the image alone
        import torch

        inputs = self.build_inputs(task, rgb)
        with torch.no_grad():
            out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        answer = self.processor.decode(out[0, inputs["input_ids"].shape[1]:], skip_special_tokens=True).strip()
        return Answer(parse_yes(answer), answer, g.score)


def parse_yes(answer: str) -> bool:
    """'Yes, ...' -> True; anything that does not start with yes -> False."""
    words = answer.strip().lower().split()
    return bool(words) and words[0].strip("\"'*().,:;!") == "yes"
