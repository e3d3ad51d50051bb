"""The llava-onevision judge backend, end to end on a tiny random LLaVA-OneVision saved locally.

No weights can be downloaded here, so the model is random: the tests check the plumbing (loading
by path, the prompt, the image-token expansion the model accepts, decoding and the yes/no verdict),
not what the model sees.
"""
import numpy as np
import pytest
import torch
import transformers

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray
from operators.judge.backends import LlavaOneVisionJudge, parse_yes
from operators.judge.gate import GateResult
from operators.judge.llava_inputs import ImageChatInputs, image_feature_count
from operators.judge.operator import Judge
from operators.msgs import RGBD, FeatureMap, Intrinsics, Pose, TaskEmbedding

TASK = "find the red chair"
CROP, PATCH = 32, 8   # 4×4 features per crop
PINPOINTS = [[CROP, CROP], [CROP, 2 * CROP], [2 * CROP, CROP], [2 * CROP, 2 * CROP]]
CHAT = ("{% for m in messages %}<|im_start|>{{ m['role'] }}\n{% for c in m['content'] %}"
        "{% if c['type'] == 'image' %}<image>\n{% else %}{{ c['text'] }}{% endif %}{% endfor %}<|im_end|>\n"
        "{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}")


def _tokenizer():
    from tokenizers import Tokenizer, models, pre_tokenizers, trainers

    tok = Tokenizer(models.WordLevel(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    corpus = [LlavaOneVisionJudge.PROMPT.format(task=TASK), "yes no user assistant a couch"]
    tok.train_from_iterator(corpus, trainers.WordLevelTrainer(
        special_tokens=["<unk>", "<|im_start|>", "<|im_end|>", "<image>", "<video>"]))
    fast = transformers.PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", pad_token="<unk>",
                                                eos_token="<|im_end|>", extra_special_tokens={"image_token": "<image>"})
    fast.chat_template = CHAT
    return fast


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    from transformers import (LlavaOnevisionConfig, LlavaOnevisionForConditionalGeneration, Qwen2Config,
                              SiglipVisionConfig)
    from transformers.models.llava_onevision.image_processing_pil_llava_onevision import (
        LlavaOnevisionImageProcessorPil)

    torch.set_num_threads(1)
    torch.manual_seed(0)
    tok = _tokenizer()
    cfg = LlavaOnevisionConfig(
        vision_config=SiglipVisionConfig(hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                                         num_attention_heads=2, image_size=CROP, patch_size=PATCH,
                                         vision_use_head=False),
        text_config=Qwen2Config(vocab_size=len(tok), hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                                num_attention_heads=2, num_key_value_heads=1, max_position_embeddings=1024),
        image_token_index=tok.convert_tokens_to_ids("<image>"), video_token_index=tok.convert_tokens_to_ids("<video>"),
        image_grid_pinpoints=PINPOINTS)
    model = LlavaOnevisionForConditionalGeneration(cfg).eval()
    model.generation_config.pad_token_id = tok.pad_token_id
    d = tmp_path_factory.mktemp("llava-tiny")
    model.save_pretrained(d)
    tok.save_pretrained(d)
    images = LlavaOnevisionImageProcessorPil(size={"height": CROP, "width": CROP}, image_grid_pinpoints=PINPOINTS)
    images.save_pretrained(d)
    return d


@pytest.fixture(scope="module")
def judge(model_dir):
    return LlavaOneVisionJudge(str(model_dir), max_new_tokens=8)


def _frame():
    return np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)


def _gate(score=0.7):
    return GateResult(score=score, hot_fraction=0.1, valid_fraction=1.0, peak_uv=(32, 24), peak_depth=1.5,
                      rel=np.zeros((12, 16), np.float32))


def _model_features(model, inputs) -> int:
    with torch.no_grad():
        out = model.model.get_image_features(inputs["pixel_values"], inputs["image_sizes"],
                                             batch_num_images=inputs["batch_num_images"])
    return int(out.pooler_output[0].shape[0])


def test_loads_by_path_and_expands_the_image_token(judge):
    assert isinstance(judge.processor, ImageChatInputs)   # the directory has no processor_config.json
    prompt = judge.prompt(TASK)
    assert TASK in prompt and prompt.count("<image>") == 1 and prompt.endswith("assistant\n")
    inputs = judge.build_inputs(TASK, _frame())
    ids = inputs["input_ids"][0]
    n_image = int((ids == judge.model.config.image_token_id).sum())
    # 48×64 -> 64×64 grid of 2×2 crops = 8×8 features, 6 rows after unpadding, each with a newline: 16 + 6·9
    assert n_image == image_feature_count(judge.model.config, 48, 64) == 70 == _model_features(judge.model, inputs)
    assert TASK in judge.processor.decode(ids, skip_special_tokens=False)


@pytest.mark.parametrize("aspect", ["anyres_max_9", "anyres_max_1"])
def test_feature_count_matches_the_model_over_shapes(judge, aspect):
    cfg = judge.model.config
    old, cfg.vision_aspect_ratio = cfg.vision_aspect_ratio, aspect   # max_1 exercises the downsampling branch
    try:
        for h, w in [(48, 64), (64, 48), (30, 100), (32, 32), (100, 20), (17, 23)]:
            rgb = np.zeros((h, w, 3), np.uint8)
            inputs = judge.build_inputs(TASK, rgb)
            n_image = int((inputs["input_ids"][0] == cfg.image_token_id).sum())
            assert n_image == _model_features(judge.model, inputs), (h, w, aspect)
    finally:
        cfg.vision_aspect_ratio = old


def test_judge_answer_plumbing(judge):
    ans = judge.judge(TASK, _gate(0.7), _frame(), None)
    assert isinstance(ans.description, str) and isinstance(ans.done, bool)
    assert ans.done == parse_yes(ans.description) and ans.score == pytest.approx(0.7)
    tok = judge.processor.tokenizer
    gen = judge.model.generation_config
    try:
        for word, done in (("yes", True), ("no", False)):
            # Bias decoding towards one word: the random model then answers it, through generate and decode.
            gen.sequence_bias = {(tok.convert_tokens_to_ids(word),): 100.0}
            ans = judge.judge(TASK, _gate(), _frame(), None)
            assert ans.description.split()[0] == word and ans.done is done
    finally:
        gen.sequence_bias = None


def test_judge_operator_runs_the_llava_backend(model_dir):
    h = Harness(Judge, {"backend": "llava-onevision", "model_path": str(model_dir), "min_hot_fraction": 0.0})
    D = 4
    comps = np.eye(D, dtype=np.float32)
    h.feed("task", TaskEmbedding(text=TASK, backend="test", embedding=NDArray.of(comps[0]),
                                 negatives=NDArray.of(comps[1:2]), pca_mean=NDArray.of(np.zeros(D, np.float32)),
                                 pca_components=NDArray.of(comps)))
    frame = RGBD(rgb=NDArray.of(_frame()), depth=NDArray.of(np.full((48, 64), 1.0, np.float32)),
                 intrinsics=Intrinsics(fx=50, fy=50, cx=32, cy=24, width=64, height=48), pose=Pose())
    frame.header.stamp = 1000
    fm = FeatureMap(features=NDArray.of(np.ones((12, 16, D), np.float16)), dim=D, full_dim=D)
    fm.header.stamp = 1000
    h.feed("rgbd", frame)
    h.feed("features", fm)
    (v,) = h.take("verdict")
    assert v.backend == "llava-onevision" and v.task == TASK and v.done == parse_yes(v.description)


def test_missing_paths_raise_clear_errors(tmp_path, model_dir):
    missing = tmp_path / "no-such-model"
    with pytest.raises(FileNotFoundError, match="no-such-model"):
        LlavaOneVisionJudge(str(missing))
    with pytest.raises(FileNotFoundError, match="not found"):
        LlavaOneVisionJudge("")
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "config.json").write_bytes((model_dir / "config.json").read_bytes())
    with pytest.raises(FileNotFoundError, match="preprocessor_config.json"):
        LlavaOneVisionJudge(str(partial))


def test_image_token_id_mismatch_is_an_error(judge):
    cfg = judge.model.config.__class__.from_dict(judge.model.config.to_dict())
    cfg.image_token_id = cfg.image_token_id + 1
    with pytest.raises(ValueError, match="image_token_id"):
        ImageChatInputs(judge.processor.tokenizer, judge.processor.image_processor, cfg)
