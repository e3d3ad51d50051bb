"""Loading LLaVA-OneVision from a local directory, with or without its transformers processor.

``LlavaOnevisionProcessor`` cannot be built without torchvision (its video half needs it), yet the
judge only sends one image. Without torchvision, :class:`ImageChatInputs` stands in for it: the
tokenizer's chat template renders one ``<image>`` placeholder, which is expanded to exactly as many
tokens as the model packs image features for that image (base crop + unpadded anyres grid with a
newline per row), so the model's placeholder check holds.
"""
from __future__ import annotations

import json
import math
import os

import numpy as np


def image_feature_count(config, height: int, width: int) -> int:
    """Number of image features LLaVA-OneVision packs for one (height × width) image on its own."""
    from transformers.image_processing_utils import select_best_resolution

    crop = config.vision_config.image_size
    side = crop // config.vision_config.patch_size            # feature rows/cols of one crop
    best_h, best_w = select_best_resolution((height, width), config.image_grid_pinpoints)
    rows, cols = best_h // crop * side, best_w // crop * side
    # The image was fit-resized into the crop grid and padded; its padding rows/cols are dropped.
    if width / height > cols / rows:
        rows -= 2 * ((rows - int(round(height * (cols / width), 7))) // 2)
    else:
        cols -= 2 * ((cols - int(round(width * (rows / height), 7))) // 2)
    max_crops = int(config.vision_aspect_ratio.removeprefix("anyres_max_"))
    ratio = math.sqrt(rows * cols / (max_crops * side * side))
    if ratio > 1.1:  # large grids are downsampled to about max_crops crops' worth of features
        rows, cols = int(rows // ratio), int(cols // ratio)
    n = side * side + rows * (cols + 1)
    return n - 1 if config.vision_feature_select_strategy == "default" else n


class ImageChatInputs:
    """Tokenizer + image processor with the slice of the processor API the judge uses."""

    def __init__(self, tokenizer, image_processor, config, chat_template: str | None = None) -> None:
        self.tokenizer, self.image_processor, self.config = tokenizer, image_processor, config
        self.chat_template = chat_template or tokenizer.chat_template
        if not self.chat_template:
            raise ValueError("llava-onevision: the tokenizer has no chat template (chat_template.jinja)")
        self.image_token = getattr(tokenizer, "image_token", None) or "<image>"
        token_id = tokenizer.convert_tokens_to_ids(self.image_token)
        if token_id != config.image_token_id:
            raise ValueError(f"llava-onevision: tokenizer maps {self.image_token!r} to {token_id}, "
                             f"the model expects image_token_id {config.image_token_id}")

    def apply_chat_template(self, conversation: list[dict], add_generation_prompt: bool = True) -> str:
        return self.tokenizer.apply_chat_template(conversation, chat_template=self.chat_template, tokenize=False,
                                                  add_generation_prompt=add_generation_prompt)

    def __call__(self, images: np.ndarray, text: str, return_tensors: str = "pt"):
        from transformers import BatchFeature

        if text.count(self.image_token) != 1:
            raise ValueError(f"llava-onevision: prompt must hold one {self.image_token!r}, "
                             f"found {text.count(self.image_token)}")
        pixels = self.image_processor(images=images, return_tensors=return_tensors)
        h, w = (int(v) for v in pixels["image_sizes"][0])
        text = text.replace(self.image_token, self.image_token * image_feature_count(self.config, h, w))
        ids = self.tokenizer(text, add_special_tokens=False, return_tensors=return_tensors)
        return BatchFeature({**ids, **pixels})

    def decode(self, ids, skip_special_tokens: bool = True) -> str:
        return self.tokenizer.decode(ids, skip_special_tokens=skip_special_tokens)


def _legacy_chat_template(path: str) -> str | None:
    """The processor's template from an older checkpoint's chat_template.json (the tokenizer's own
    template in such checkpoints is often text-only)."""
    f = os.path.join(path, "chat_template.json")
    if os.path.isfile(f) and not os.path.isfile(os.path.join(path, "chat_template.jinja")):
        with open(f, encoding="utf-8") as fh:
            return json.load(fh)["chat_template"]
    return None


def load_llava(path: str, device: str = "cpu"):
    """(model, processor-like) from a local directory; the real processor where it can be built."""
    if not path or not os.path.isdir(path):
        raise FileNotFoundError(
            f"llava-onevision: model directory {path!r} not found; download the weights "
            "(e.g. llava-hf/llava-onevision-qwen2-0.5b-ov-hf) and pass judge params model_path: DIR")
    for name in ("config.json", "preprocessor_config.json", "tokenizer_config.json"):
        if not os.path.isfile(os.path.join(path, name)):
            raise FileNotFoundError(f"llava-onevision: {os.path.join(path, name)} is missing "
                                    "(a LLaVA-OneVision directory holds model, tokenizer and image processor)")
    from transformers import (AutoImageProcessor, AutoProcessor, AutoTokenizer,
                              LlavaOnevisionForConditionalGeneration)
    from transformers.utils import is_torchvision_available

    model = LlavaOnevisionForConditionalGeneration.from_pretrained(path).to(device).eval()
    # The real processor needs torchvision and its own config (num_image_tokens etc.).
    if is_torchvision_available() and os.path.isfile(os.path.join(path, "processor_config.json")):
        return model, AutoProcessor.from_pretrained(path)
    processor = ImageChatInputs(AutoTokenizer.from_pretrained(path), AutoImageProcessor.from_pretrained(path),
                                model.config, _legacy_chat_template(path))
    return model, processor
