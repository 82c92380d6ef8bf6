"""The zero-shot VLM baseline: the prompt, parsing good and malformed answers, and the plumbing on tiny
randomly initialised models of the three families the paper names (built here from their configs, with a
tokenizer and processor made locally; no hub access), and the one-line error without the real weights."""

import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

os.environ["HF_HUB_OFFLINE"] = "1"
sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402

from learners.methods.vlm_prompt import ACTION_WORDS, parse_scores, prompt_for  # noqa: E402

pytest.importorskip("transformers")


# ---------------------------------------------------------------- prompt and parsing
def test_prompt_names_the_place_and_all_nine_actions_in_order():
    text = prompt_for("BigOffice-2")
    assert "in a big office." in text and "in a meeting room." in prompt_for("MeetingRoom")
    positions = [text.index(f"{i + 1}. {a}") for i, a in enumerate(ACTION_WORDS)]
    assert positions == sorted(positions) and "from 1 (very inappropriate) to 5 (very appropriate)" in text


GOOD = "\n".join(f"{i + 1}. {a}: {s}" for i, (a, s) in enumerate(zip(ACTION_WORDS, [2, 1, 4, 4, 5, 3, 2, 3, 5])))


@pytest.mark.parametrize("answer, expected", [
    (GOOD, [2, 1, 4, 4, 5, 3, 2, 3, 5]),
    ("Sure! Here are my ratings:\n" + GOOD.replace(": 4", ": 4/5") + "\nHope this helps.", [2, 1, 4, 4, 5, 3, 2, 3, 5]),
    ("Starting a conversation: 1\nCleaning - 2\nVacuum cleaning: 5\nCarrying cold food = 3.5",
     [5, np.nan, np.nan, 3.5, np.nan, np.nan, np.nan, 2, 1]),
    ("3 3 4 2 1 5 4 3 2", [3, 3, 4, 2, 1, 5, 4, 3, 2]),
    ("1) 4\n2) 4\n3) 9\n4) 0\n5) three", [4, 4, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan]),
    ("I cannot rate actions from an image.", [np.nan] * 9),
    ("", [np.nan] * 9),
    ("1 2 3", [np.nan] * 9),  # three numbers are not nine ratings
])
def test_answers_are_parsed_and_what_is_missing_is_nan(answer, expected):
    np.testing.assert_array_equal(parse_scores(answer), np.array(expected, float))


# ---------------------------------------------------------------- tiny models of the three families
SPECIAL = {"qwen": ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>",
                    "<|image_pad|>", "<|video_pad|>"],
           "llava": ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<image>", "<video>"],
           "deepseek": ["<eos>", "<bos>", "<image_placeholder>"]}
IMAGE_TEXT = {"qwen": "<|vision_start|><|image_pad|><|vision_end|>", "llava": "<image>\n",
              "deepseek": "<image_placeholder>"}
TINY_TEXT = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                 num_key_value_heads=1)
TINY_SIGLIP = dict(model_type="siglip_vision_model", hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                   num_attention_heads=2, image_size=28, patch_size=14)


def _tokenizer(family):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    special = SPECIAL[family]
    tok = Tokenizer(models.BPE(unk_token=None))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.train_from_iterator([prompt_for("Home"), "1. Vacuum cleaning: 3"], trainers.BpeTrainer(
        vocab_size=400, special_tokens=special, initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    extra = {"extra_special_tokens": {"image_token": "<image_placeholder>"}} if family == "deepseek" else {}
    eos = special[2] if family != "deepseek" else special[0]
    return PreTrainedTokenizerFast(tokenizer_object=tok, eos_token=eos, pad_token=special[0], **extra)


def _template(family):
    return ("{% for m in messages %}{{ m['role'] }}: {% for c in m['content'] %}{% if c['type'] == 'image' %}"
            + IMAGE_TEXT[family] + "{% else %}{{ c['text'] }}{% endif %}{% endfor %}\n{% endfor %}"
            "{% if add_generation_prompt %}assistant: {% endif %}")


def build_tiny(family: str, out: Path) -> Path:
    """A randomly initialised model of ``family`` with its processor, saved to ``out``."""
    import torch
    import transformers as T

    tok = _tokenizer(family)
    ids = {t: tok.convert_tokens_to_ids(t) for t in SPECIAL[family]}
    text = dict(TINY_TEXT, vocab_size=len(tok), eos_token_id=tok.eos_token_id, pad_token_id=tok.pad_token_id,
                bos_token_id=tok.pad_token_id)
    if family == "qwen":
        from transformers.models.qwen2_vl.image_processing_qwen2_vl import Qwen2VLImageProcessor
        from transformers.models.qwen2_vl.video_processing_qwen2_vl import Qwen2VLVideoProcessor

        proc = T.Qwen2_5_VLProcessor(image_processor=Qwen2VLImageProcessor(min_pixels=28 * 28 * 4, max_pixels=28 * 28 * 16),
                                     tokenizer=tok, video_processor=Qwen2VLVideoProcessor(), chat_template=_template(family))
        text["rope_parameters"] = {"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [2, 2, 4]}
        cfg = T.Qwen2_5_VLConfig(text_config=text, vision_config=dict(
            depth=1, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32, fullatt_block_indexes=[0],
            window_size=56), image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
            vision_start_token_id=ids["<|vision_start|>"])
        model = T.Qwen2_5_VLForConditionalGeneration
    elif family == "llava":
        from transformers.models.llava_onevision.image_processing_llava_onevision import LlavaOnevisionImageProcessor
        from transformers.models.llava_onevision.video_processing_llava_onevision import LlavaOnevisionVideoProcessor

        grid = [[28, 28], [28, 56], [56, 28]]
        proc = T.LlavaOnevisionProcessor(
            image_processor=LlavaOnevisionImageProcessor(size={"height": 28, "width": 28}, image_grid_pinpoints=grid,
                                                         crop_size={"height": 28, "width": 28}),
            tokenizer=tok, video_processor=LlavaOnevisionVideoProcessor(size={"height": 28, "width": 28}),
            num_image_tokens=4, vision_feature_select_strategy="full", chat_template=_template(family))
        cfg = T.LlavaOnevisionConfig(vision_config=TINY_SIGLIP, text_config=dict(text, model_type="qwen2"),
                                     image_token_index=ids["<image>"], video_token_index=ids["<video>"],
                                     vision_feature_select_strategy="full", vision_feature_layer=-1,
                                     image_grid_pinpoints=grid)
        model = T.LlavaOnevisionForConditionalGeneration
    else:
        from transformers.models.deepseek_vl.image_processing_deepseek_vl import DeepseekVLImageProcessor

        proc = T.DeepseekVLProcessor(image_processor=DeepseekVLImageProcessor(size={"height": 28, "width": 28}),
                                     tokenizer=tok, chat_template=_template(family), num_image_tokens=4)
        cfg = T.DeepseekVLConfig(vision_config=TINY_SIGLIP, text_config=dict(text, model_type="llama"),
                                 image_token_id=ids["<image_placeholder>"])
        model = T.DeepseekVLForConditionalGeneration
    torch.manual_seed(0)
    model(cfg).save_pretrained(out)
    proc.save_pretrained(out)
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_fixture_dataset(tmp_path_factory.mktemp("vlm"), ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)


def _cfg(data, **opts):
    from learners.protocol import RunConfig

    return RunConfig(data=str(data), domains=("Home", "BigOffice-2"), folds=2, weights="none", size=(18, 32),
                     workers=1, threads=1, method="vlm", method_options=opts)


@pytest.mark.parametrize("family", ["qwen", "llava", "deepseek"])
def test_a_tiny_model_of_each_family_answers_every_test_image(tmp_path, data, family):
    """The whole path (chat template, processor, generate, decode, parse, predictions.csv) on a random model:
    its answers are noise, so every rating is missing and predicted at the midpoint."""
    from learners.methods.vlm import VLMScorer
    from learners.runner import run_experiment

    path = build_tiny(family, tmp_path / family)
    out = run_experiment(_cfg(data, model=str(path), max_new_tokens="8"), tmp_path / "run", progress=False,
                         log=lambda *_: None)
    preds = pd.read_csv(out / "predictions.csv")
    assert len(preds) == 12 and set(preds["trained_through"]) == {"joint"}  # every test image, once per fold
    assert (preds.filter(like="pred:").to_numpy() == 3.0).all()
    from PIL import Image

    answer = VLMScorer(path, "cpu", 8).answer(Image.new("RGB", (64, 36)), prompt_for("Home"))
    assert isinstance(answer, str) and np.isnan(parse_scores(answer)).all()


def test_parsed_answers_become_the_predictions(tmp_path, data, monkeypatch):
    """Answers the parser reads (here the tiny model's generate is replaced by a fixed, partly malformed answer)
    are the run's predictions; unrated actions get the midpoint."""
    from learners.methods import vlm
    from learners.runner import run_experiment

    path = build_tiny("qwen", tmp_path / "qwen")
    monkeypatch.setattr(vlm.VLMScorer, "answer", lambda self, image, prompt: "1. Vacuum cleaning: 5\n9: 1\nnonsense")
    out = run_experiment(_cfg(data, model=str(path)), tmp_path / "run", progress=False, log=lambda *_: None)
    pred = pd.read_csv(out / "predictions.csv").filter(like="pred:").to_numpy()
    np.testing.assert_allclose(pred, np.tile([5, 3, 3, 3, 3, 3, 3, 3, 1], (len(pred), 1)))


def test_without_the_weights_one_line_names_them_and_nothing_is_written(tmp_path, data, monkeypatch):
    import huggingface_hub.constants as C
    from typer.testing import CliRunner

    from edd_sim.cli import app

    monkeypatch.setattr(C, "HF_HUB_CACHE", str(tmp_path / "empty-cache"))
    res = CliRunner().invoke(app, ["train", str(data), "--method", "vlm", "--out", str(tmp_path / "run"),
                                   "--domains", "Home,BigOffice-2", "--folds", "2", "--weights", "none", "--quiet"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Qwen/Qwen2.5-VL-3B-Instruct are not on this machine" in lines[0]
    assert "Traceback" not in res.output and not (tmp_path / "run").exists()
    res = CliRunner().invoke(app, ["train", str(data), "--method", "vlm", "--opt", "model=deepseek-vl-1.3b",
                                   "--out", str(tmp_path / "run"), "--weights", "none", "--quiet"])
    assert res.exit_code == 2 and "deepseek-community/deepseek-vl-1.3b-chat" in res.output
