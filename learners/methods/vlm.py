"""Zero-shot vision-language models as baselines (``--method vlm --opt model=NAME|PATH``).

The VLM is queried with each test image and the prompt of :mod:`.vlm_prompt`; its answer is
parsed into the nine ratings. Nothing is trained: the run has one step (all domains, like
joint) whose predictions are the model's answers, so the same predictions.csv, metrics and
tables come out as for any other method. An action the answer does not rate is predicted
at the scale's midpoint (3) and counted; the counts are logged and kept in the history.

Models (Hugging Face ids, as the EDD paper names them): ``qwen2.5-vl-3b``
(Qwen/Qwen2.5-VL-3B-Instruct), ``llava-onevision-0.5b`` (llava-hf/llava-onevision-qwen2-0.5b-ov-hf),
``deepseek-vl-1.3b`` (deepseek-community/deepseek-vl-1.3b-chat), or a local folder holding a
model and its processor. Weights are only ever read from the local Hugging Face cache or that
folder (offline); where they are not there the run stops before anything is written, with one
message naming them.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from . import MethodError, register
from .base import Method, Option
from .vlm_prompt import parse_scores, prompt_for

MODELS = {"qwen2.5-vl-3b": "Qwen/Qwen2.5-VL-3B-Instruct",
          "llava-onevision-0.5b": "llava-hf/llava-onevision-qwen2-0.5b-ov-hf",
          "deepseek-vl-1.3b": "deepseek-community/deepseek-vl-1.3b-chat"}
MIDPOINT = 3.0


def local_model(name: str) -> Path:
    """The local folder of model ``name`` (a MODELS key, a Hugging Face id or a path); MethodError if absent."""
    if Path(name).expanduser().is_dir():
        return Path(name).expanduser()
    repo = MODELS.get(name, name)
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    try:
        return Path(snapshot_download(repo, local_files_only=True))
    except (LocalEntryNotFoundError, OSError, ValueError):
        from huggingface_hub.constants import HF_HUB_CACHE

        raise MethodError(
            f"--method vlm: the weights of {repo} are not on this machine (looked in the Hugging Face cache "
            f"{HF_HUB_CACHE}; nothing is downloaded at run time): fetch them where there is network "
            f"(`huggingface-cli download {repo}`) and copy the cache here, or pass --opt model=PATH to a "
            f"folder with the model and its processor") from None


class VLMScorer:
    """A local VLM and its processor; :meth:`answer` gives the text it generates for one image."""

    def __init__(self, path: Path, device, max_new_tokens: int = 96):
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        import torch
        from transformers import AutoModelForImageTextToText, AutoProcessor

        self.torch = torch
        self.processor = AutoProcessor.from_pretrained(path, local_files_only=True)
        dtype = torch.bfloat16 if torch.device(device).type == "cuda" else torch.float32
        self.model = AutoModelForImageTextToText.from_pretrained(path, local_files_only=True, dtype=dtype)
        self.model.to(device).eval()
        self.device, self.max_new_tokens = device, max_new_tokens

    def answer(self, image, prompt: str) -> str:
        messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": prompt}]}]
        text = self.processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
        inputs = self.processor(text=[text], images=[image], return_tensors="pt").to(self.device)
        with self.torch.no_grad():
            out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        new = out[:, inputs["input_ids"].shape[1]:]
        return self.processor.batch_decode(new, skip_special_tokens=True)[0]


@register
class VLM(Method):
    name = "vlm"
    summary = "zero-shot vision-language model (Qwen2.5-VL-3B, LLaVA-OneVision-0.5B, DeepSeek-VL-1.3B)"
    joint = True
    regime = "joint"
    options = {"model": Option("qwen2.5-vl-3b", f"{' | '.join(MODELS)} | a Hugging Face id | a local folder"),
               "max_new_tokens": Option(96, "tokens the model may generate per answer", low=8),
               "image_width": Option(448, "the image is resized to this width (aspect kept) before the processor",
                                     low=28)}

    @classmethod
    def check(cls, cfg) -> None:
        local_model(dict(cfg.method_options).get("model", cls.options["model"].default))

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.scorer = None
        self.unparsed = 0

    def fit(self, train_idx, val_idx, *, seed, on_epoch=None) -> list[dict]:
        return [{"epoch": 0, "train_loss": math.nan, "val_loss": math.nan, "best_val": math.nan, "improved": False,
                 "lr": 0.0, "samples": 0, "train_s": 0.0, "epoch_s": 0.0}]  # zero-shot: nothing to train

    def predict(self, idx) -> np.ndarray:
        from PIL import Image

        if self.scorer is None:
            self.scorer = VLMScorer(local_model(self.opts["model"]), self.ctx.device, self.opts["max_new_tokens"])
        rows = self.ctx.rows.iloc[np.asarray(idx, np.int64)]
        out, missing = [], 0
        for _, row in rows.iterrows():
            image = Image.open(row["image_path"]).convert("RGB")
            w = self.opts["image_width"]
            image = image.resize((w, max(28, round(image.height * w / image.width))))
            scores = parse_scores(self.scorer.answer(image, prompt_for(row["domain"])))
            missing += int(np.isnan(scores).sum())
            out.append(np.where(np.isnan(scores), MIDPOINT, np.clip(scores, 1, 5)))
        self.unparsed += missing
        if missing:
            print(f"vlm: {missing} of {9 * len(rows)} ratings were not in the answers; predicted {MIDPOINT:g} for them")
        return (np.asarray(out, float).reshape(-1, 9) - 1) / 4

    def state_dict(self) -> dict:
        return {"unparsed": self.unparsed}

    def load_state_dict(self, state) -> None:
        self.unparsed = int(state.get("unparsed", 0))
