"""cosmo.Tokenizer: bert-base-uncased WordPiece for instructions.

Oracles: the vocabulary's line numbers (id = line - 1), HF BertTokenizer's
ids in tests/fixtures/bert/expected_ids.json (the same vocab.txt as
shared/data/bert, md5 64800d5d...), and the `instr_encodings` that vln's
tokenizer writes into a synthetic world.
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest

import cosmo

BERT = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "bert"
VOCAB = BERT / "vocab.txt"


@pytest.fixture(scope="module")
def tok():
    return cosmo.Tokenizer.from_vocab(VOCAB)


@pytest.fixture(scope="module")
def line_ids():
    """token -> id, from the vocabulary's line numbers."""
    return {t: i for i, t in enumerate(VOCAB.read_text(encoding="utf-8").splitlines())}


class TestTokenizer:
    def test_known_sentence(self, tok, line_ids):
        want = [line_ids[t] for t in ["[CLS]", "walk", "past", "the", "table", "[SEP]"]]
        assert want == [101, 3328, 2627, 1996, 2795, 102]
        assert tok.encode("walk past the table") == want
        # Lower-casing, punctuation split off, wordpieces for an unknown word.
        assert "doorways" not in line_ids and "doorway" in line_ids
        assert tok.encode("Walk past the TABLE, doorways.") == [
            line_ids[t]
            for t in ["[CLS]", "walk", "past", "the", "table", ",", "doorway", "##s", ".", "[SEP]"]
        ]

    def test_hf_bert_ids(self, tok):
        expected = json.loads((BERT / "expected_ids.json").read_text())
        cases = expected["cases"]
        assert len(cases) > 150 and expected["max_len"] == tok.max_len == 200
        for case in cases:
            assert tok.encode(case["text"]) == case["ids"], case["text"]
        assert tok.encode_batch([c["text"] for c in cases]) == [c["ids"] for c in cases]

    def test_equals_vln_instr_encodings(self, tmp_path):
        w = cosmo.synth(tmp_path / "w", houses=3, train_paths=1, unseen_paths=1, vocab=VOCAB)
        tok = cosmo.Tokenizer.from_vocab(VOCAB)
        items = json.loads(w["annotations"]["r2r"]["val_unseen"].read_text())
        items += json.loads(w["annotations"]["reverie"]["train"].read_text())
        assert items
        for it in items:
            assert tok.encode_batch(it["instructions"]) == it["instr_encodings"]

    def test_special_ids(self, tok, line_ids):
        got = (tok.pad_id, tok.unk_id, tok.cls_id, tok.sep_id, tok.mask_id)
        assert got == tuple(line_ids[t] for t in ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"])
        assert got == (0, 100, 101, 102, 103)
        assert tok.vocab_size == len(line_ids) == 30522
        assert tok.token_to_id("table") == 2795 and tok.token_to_id("no-such-token") is None
        assert tok.id_to_token(2795) == "table" and tok.id_to_token(10**6) is None

    def test_truncation_keeps_cls_and_sep(self):
        short = cosmo.Tokenizer.from_vocab(VOCAB, max_len=4)
        assert short.max_len == 4
        assert short.encode("walk past the table") == [101, 3328, 2627, 102]

    def test_decode(self, tok):
        ids = tok.encode("Walk past the TABLE, doorways.")
        assert tok.decode(ids) == "walk past the table, doorways."
        assert tok.decode(np.array(ids)) == "walk past the table, doorways."

    def test_padded_batch(self, tok):
        texts = ["walk past the table", "stop", ""]
        lists = tok.encode_batch(texts)
        ids, mask = tok.encode_batch(texts, pad=True)
        assert (ids.dtype, mask.dtype, ids.shape, mask.shape) == (
            np.dtype(np.int64), np.dtype(bool), (3, 6), (3, 6)
        )
        for row, m, want in zip(ids, mask, lists):
            assert row[: len(want)].tolist() == want
            assert (row[len(want):] == tok.pad_id).all()
            assert m.tolist() == [True] * len(want) + [False] * (6 - len(want))
        ids, mask = tok.encode_batch([], pad=True)
        assert ids.shape == mask.shape == (0, 0)

    def test_repr(self, tok):
        assert repr(tok) == f"Tokenizer.from_vocab({str(VOCAB)!r}, max_len=200)"

    def test_save_and_from_file(self, tok, tmp_path):
        f = tmp_path / "tokenizer.json"
        tok.save(f)
        loaded = cosmo.Tokenizer.from_file(f)
        assert repr(loaded) == f"Tokenizer.from_file({str(f)!r}, max_len=200)"
        assert loaded.encode("Walk past the TABLE, doorways.") == tok.encode("Walk past the TABLE, doorways.")
        assert (loaded.pad_id, loaded.cls_id, loaded.sep_id) == (0, 101, 102)
        msg = f"[Errno 17] already exists; pass force=True to replace it: '{f}'"
        with pytest.raises(FileExistsError, match=f"^{re.escape(msg)}$") as e:
            tok.save(f)
        assert e.value.filename == str(f)
        cosmo.Tokenizer.from_vocab(VOCAB, max_len=5).save(f, force=True)
        assert cosmo.Tokenizer.from_file(f).encode("walk past the table") == [101, 3328, 2627, 1996, 2795, 102]


class TestTokenizerErrors:
    def test_missing_vocab(self, tmp_path):
        f = tmp_path / "vocab.txt"
        with pytest.raises(FileNotFoundError, match=re.escape(str(f))) as e:
            cosmo.Tokenizer.from_vocab(f)
        assert e.value.filename == str(f)

    def test_vocab_without_special_tokens(self, tmp_path):
        f = tmp_path / "vocab.txt"
        f.write_text("walk\npast\n")
        msg = f"{f}: [PAD]: special token missing from the vocabulary"
        with pytest.raises(cosmo.DataError, match=f"^{re.escape(msg)}$") as e:
            cosmo.Tokenizer.from_vocab(f)
        assert (e.value.path, e.value.key) == (str(f), "[PAD]")

    def test_max_len_too_small(self):
        msg = f"{VOCAB}: max_len: 1: need room for [CLS] and [SEP]"
        with pytest.raises(cosmo.DataError, match=f"^{re.escape(msg)}$") as e:
            cosmo.Tokenizer.from_vocab(VOCAB, max_len=1)
        assert (e.value.path, e.value.key) == (str(VOCAB), "max_len")

    def test_from_file_needs_tokenizer_json(self):
        msg = f"{VOCAB}: tokenizer: not a usable tokenizer.json: "
        with pytest.raises(cosmo.DataError, match=f"^{re.escape(msg)}") as e:
            cosmo.Tokenizer.from_file(VOCAB)
        assert (e.value.path, e.value.key) == (str(VOCAB), "tokenizer")

    def test_batch_of_one_string_is_refused(self, tok):
        with pytest.raises(TypeError):
            tok.encode_batch("walk past the table")
