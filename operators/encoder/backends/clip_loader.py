"""Building CLIP ViT-B/16 and its tokenizer, and loading weights from local files.

Two implementations of the towers, one set of weights:

1. open_clip's own ``CLIP`` (``open_clip.create_model("ViT-B-16")``) when ``import open_clip``
   works — a machine with torchvision;
2. otherwise :mod:`.clip_model`, our plain-torch ViT-B/16 with open_clip's exact parameter
   names (a test checks it against open_clip's model code output for output).

Either way the weights come from a file the user names (``.safetensors``, a torch ``state_dict``
— possibly nested under ``state_dict``/``model`` or prefixed ``module.`` — or OpenAI's
TorchScript ``ViT-B-16.pt``) and load with ``strict=True``. Nothing is ever downloaded.

The tokenizer is open_clip's BPE tokenizer (``open_clip/tokenizer.py`` with its shipped
``bpe_simple_vocab_16e6.txt.gz``). That module imports no torchvision, so where the package
cannot be imported it is loaded on its own from the installed package's files.
"""
from __future__ import annotations

import importlib.util
import logging
import sys
import warnings
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, Sequence

import torch
from torch import nn

from .clip_model import CLIP

log = logging.getLogger(__name__)

ARCH = "ViT-B-16"
_OPENAI_EXTRA_KEYS = ("input_resolution", "context_length", "vocab_size")


@lru_cache(maxsize=1)
def open_clip_module():
    """The real open_clip package, or None where it cannot be imported (no torchvision)."""
    try:
        import open_clip
        return open_clip
    except Exception as e:  # ImportError, or errors raised inside its imports
        log.debug("open_clip not importable (%s); using the built-in ViT-B/16", e)
        return None


@lru_cache(maxsize=1)
def _standalone_tokenizer_module():
    spec = importlib.util.find_spec("open_clip")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("CLIP backends need open_clip_torch installed for its BPE tokenizer "
                           "and vocabulary: pip install open-clip-torch")
    path = Path(list(spec.submodule_search_locations)[0]) / "tokenizer.py"
    name = "atlas_flow_open_clip_tokenizer"
    mod_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(mod_spec)
    sys.modules[name] = module
    mod_spec.loader.exec_module(module)
    return module


def tokenizer(context_length: int = 77) -> Callable[[Sequence[str]], torch.Tensor]:
    """texts -> N×context_length int64 token ids (start token, BPE, end token, zero padding)."""
    oc = open_clip_module()
    tokenize = oc.tokenize if oc is not None else _standalone_tokenizer_module().tokenize
    return lambda texts: tokenize(list(texts), context_length=context_length)


@dataclass(frozen=True)
class LoadedCLIP:
    model: nn.Module
    implementation: str          # "open_clip" | "atlas-flow"
    quick_gelu: bool
    weights: str                 # file, or "" for random init


def read_state_dict(path: str | Path) -> tuple[dict[str, torch.Tensor], bool]:
    """A CLIP state dict from a local file; the flag says it was OpenAI's TorchScript archive
    (whose models use QuickGELU)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"CLIP ViT-B/16 weights not found: {p}")
    jit = _is_torchscript(p)
    if p.suffix == ".safetensors":
        from safetensors.torch import load_file
        sd = load_file(str(p))
    elif jit:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)      # OpenAI ships TorchScript
            sd = torch.jit.load(str(p), map_location="cpu").state_dict()
    else:
        try:
            sd = torch.load(str(p), map_location="cpu", weights_only=True)
        except Exception as e:
            raise ValueError(f"{p}: not a torch state_dict, safetensors or TorchScript file ({e})") from None
    for key in ("state_dict", "model", "model_state_dict"):
        if isinstance(sd, dict) and key in sd and isinstance(sd[key], dict):
            sd = sd[key]
    if not isinstance(sd, dict):
        raise ValueError(f"{p}: no state_dict inside (got {type(sd).__name__})")
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module."):]: v for k, v in sd.items()}
    sd = {k: v for k, v in sd.items() if k not in _OPENAI_EXTRA_KEYS}
    return sd, jit


def _is_torchscript(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as z:
        return any(n.endswith("/constants.pkl") or "/code/" in n for n in z.namelist())


def build(weights: str = "", *, random_init: bool = False, quick_gelu: bool | None = None,
          prefer_open_clip: bool = True, device: str = "cpu") -> LoadedCLIP:
    """ViT-B/16 CLIP in eval mode. ``weights`` is a local file; an empty one is an error
    unless ``random_init`` (tests, timing)."""
    sd, jit = (None, False)
    if weights:
        sd, jit = read_state_dict(weights)
    elif not random_init:
        raise FileNotFoundError(
            "CLIP ViT-B/16 weights not given: set the encoder param clip.weights to a local file "
            "(e.g. open_clip_pytorch_model.bin / open_clip_model.safetensors of ViT-B-16, or "
            "OpenAI's ViT-B-16.pt); see docs/encoder.md")
    gelu = jit if quick_gelu is None else bool(quick_gelu)
    oc = open_clip_module() if prefer_open_clip else None
    if oc is not None:
        model = oc.create_model(f"{ARCH}-quickgelu" if gelu else ARCH, pretrained=None)
        impl = "open_clip"
    else:
        model = CLIP(quick_gelu=gelu)
        impl = "atlas-flow"
    if sd is not None:
        _check_keys(model, sd, weights)
        model.load_state_dict(sd, strict=True)
    log.info("CLIP %s (%s implementation, %s, weights: %s)", ARCH, impl,
             "QuickGELU" if gelu else "GELU", weights or "random init")
    return LoadedCLIP(model.to(device).eval(), impl, gelu, str(weights))


def _check_keys(model: nn.Module, sd: dict[str, torch.Tensor], source: str) -> None:
    own = model.state_dict()
    missing = [k for k in own if k not in sd]
    unexpected = [k for k in sd if k not in own]
    shape = [f"{k}: {tuple(sd[k].shape)} vs {tuple(own[k].shape)}" for k in own
             if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or shape:
        raise ValueError(
            f"{source}: not a {ARCH} CLIP checkpoint: {len(missing)} missing keys {missing[:3]}, "
            f"{len(unexpected)} unexpected {unexpected[:3]}, {len(shape)} of another shape {shape[:3]}")
