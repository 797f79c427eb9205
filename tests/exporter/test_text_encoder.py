"""The text-encoder export path on a tiny random BERT: ONNX agrees with torch and the folder loads in the service."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")
# Importing torch and transformers takes most of the ~5-15 s; the export itself is about 2 s.
pytestmark = pytest.mark.slow

from app.speech.text import TextEncoder  # noqa: E402
from exporter import text_encoder  # noqa: E402

WORDS = ["the", "bank", "river", "money", "we", "sat", "on", "went", "to", "pay", "play", "##ing", "uh", "um", "like", "."]
SENTENCES = ("we sat on the river bank", "we went to the bank to pay money .", "playing on the river bank uh")


@pytest.fixture(scope="module")
def tiny_bert(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A randomly initialised 2-layer BERT (hidden 32) with a WordPiece tokenizer over a 21-token vocabulary."""
    folder = tmp_path_factory.mktemp("tiny-bert")
    vocab = folder / "vocab.txt"
    vocab.write_text("\n".join(["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", *WORDS]) + "\n")
    tokenizer = transformers.BertTokenizerFast(vocab_file=str(vocab), do_lower_case=True, model_max_length=64)
    torch.manual_seed(0)
    config = transformers.BertConfig(vocab_size=len(WORDS) + 5, hidden_size=32, num_hidden_layers=2, num_attention_heads=2,
                                     intermediate_size=64, max_position_embeddings=64)
    transformers.BertModel(config).eval().save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    return folder


@pytest.fixture(scope="module")
def exported(tiny_bert: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("encoders") / "tiny"
    meta = text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=16, sentences=SENTENCES)
    return out, meta


def test_export_text_encoder_writes_loadable_folder(exported: tuple[Path, dict]) -> None:
    out, meta = exported
    assert sorted(p.name for p in out.iterdir()) == ["encoder.json", "model.onnx", "tokenizer.json"]
    assert json.loads((out / "encoder.json").read_text()) == meta
    assert meta["id"] == "tiny" and meta["dim"] == 32 and meta["max_length"] == 16
    assert meta["inputs"] == ["input_ids", "attention_mask", "token_type_ids"]
    assert meta["cosine"]["n_words"] == sum(len(s.split()) for s in SENTENCES)
    assert meta["quantised"] == (meta["cosine"]["mean"] >= 0.99)
    assert meta["quantisation"]["tried"][0]["recipe"] == "fp32" and meta["quantisation"]["tried"][0]["min"] > 0.9999
    assert len(meta["filler"]["vector"]) == 32 and meta["silence"]["vector"] == [0.0] * 32
    assert "/" not in meta["source"]["folder"]  # no local paths in a committed file


def test_export_text_encoder_onnx_matches_torch_word_vectors(tiny_bert: Path, exported: tuple[Path, dict]) -> None:
    out, meta = exported
    model = transformers.AutoModel.from_pretrained(tiny_bert).eval()
    loaded = TextEncoder.load(out)
    reference = TextEncoder(loaded.tokenizer, lambda feeds: model(**{k: torch.from_numpy(v) for k, v in feeds.items()}).last_hidden_state.detach().numpy(),
                            id="torch", dim=32, max_length=16, silence_vector=np.zeros(32), filler_vector=np.zeros(32))
    words = "we went to the river bank to pay money and sat on the bank playing".split()  # > 16 tokens: windows
    onnx_vectors, torch_vectors = loaded.contextual_vectors(words), reference.contextual_vectors(words)
    cos = text_encoder.cosines(onnx_vectors, torch_vectors)
    if meta["quantised"]:
        assert cos.mean() >= 0.99
    else:
        np.testing.assert_allclose(onnx_vectors, torch_vectors, atol=1e-4)
    fillers = loaded.word_vectors(["uh", "um", "like"])
    assert np.array_equal(fillers, np.tile(np.asarray(meta["filler"]["vector"], np.float32), (3, 1)))


def test_text_encoder_command_parses_defaults() -> None:
    parser = argparse.ArgumentParser()
    text_encoder.add_arguments(parser)
    args = parser.parse_args([])
    assert args.out == text_encoder.DEFAULT_OUT and args.source is None and args.quantise == "auto" and args.threshold == 0.99


def test_exporting_again_keeps_the_folder_that_bundles_were_exported_against(
        tiny_bert: Path, exported: tuple[Path, dict], tmp_path: Path) -> None:
    """Bundles hold the sha256 of encoder.json too: the same encoder exported again leaves every file as it was
    (its int8 measurements may round otherwise on another CPU); another one is written only with replace."""
    out = tmp_path / "tiny"
    first = text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=16, sentences=SENTENCES)
    marked = json.loads((out / "encoder.json").read_text()) | {"filler": "as measured on another CPU"}
    (out / "encoder.json").write_text(json.dumps(marked))
    written = {p.name: p.read_bytes() for p in out.iterdir()}
    again = text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=16, sentences=SENTENCES)
    assert again == marked | {"unchanged": True} and "unchanged" not in first
    assert {p.name: p.read_bytes() for p in out.iterdir()} == written
    with pytest.raises(text_encoder.ExporterError, match="already holds another text encoder.*--replace"):
        text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=12, sentences=SENTENCES)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == written  # refused before anything changed
    replaced = text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=12, sentences=SENTENCES,
                                                replace=True)
    assert replaced["max_length"] == 12 and json.loads((out / "encoder.json").read_text()) == replaced


def test_a_folder_whose_encoder_json_cannot_be_read_is_refused_before_the_export(tiny_bert: Path, tmp_path: Path) -> None:
    for name, content in (("encoder.json", b'{"id": "tin'), ("encoder.json", b"[]"), ("encoder.json", b"\xff\xfe{"),
                          ("model.onnx", b"onnx")):  # cut short, not an object, not UTF-8, files without encoder.json
        out = tmp_path / name / str(len(content))
        out.mkdir(parents=True)
        (out / name).write_bytes(content)
        with pytest.raises(text_encoder.ExporterError, match="encoder.json cannot be read.*--replace"):
            text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=16, sentences=SENTENCES)
        assert (out / name).read_bytes() == content
    written = text_encoder.export_text_encoder(tiny_bert, out, encoder_id="tiny", max_length=16, sentences=SENTENCES,
                                               replace=True)
    assert json.loads((out / "encoder.json").read_text()) == written
