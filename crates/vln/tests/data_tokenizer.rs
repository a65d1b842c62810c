//! Tokenizer ids against HF's BertTokenizer (tests/fixtures/bert/expected_ids.json,
//! written by make_expected_ids.py from real R2R/REVERIE instructions and edge
//! cases: punctuation, digits, accents, CJK, control characters, truncation).

use std::path::{Path, PathBuf};

use vln::tokenizer::{InstrTokenizer, MAX_INSTR_LEN};

fn bert(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/bert")
        .join(name)
}

fn cases() -> Vec<(String, String, Vec<u32>)> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(bert("expected_ids.json")).unwrap()).unwrap();
    assert_eq!(v["max_len"], MAX_INSTR_LEN);
    v["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let ids = c["ids"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as u32)
                .collect();
            (
                c["source"].as_str().unwrap().to_string(),
                c["text"].as_str().unwrap().to_string(),
                ids,
            )
        })
        .collect()
}

#[test]
fn ids_match_hf_bert_tokenizer() {
    let tok = InstrTokenizer::from_vocab(bert("vocab.txt")).unwrap();
    let cases = cases();
    assert!(cases.len() > 150);
    let sources: std::collections::HashSet<_> = cases.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(sources.len(), 9, "both tasks, all splits, and edge cases");
    for (source, text, want) in &cases {
        assert_eq!(&tok.encode(text).unwrap(), want, "{source}: {text:?}");
    }
    // The batch path gives the same ids in the same order.
    let texts: Vec<&str> = cases.iter().map(|c| c.1.as_str()).collect();
    let batch = tok.encode_batch(&texts).unwrap();
    for ((_, text, want), got) in cases.iter().zip(&batch) {
        assert_eq!(got, want, "{text:?}");
    }
}

#[test]
fn special_tokens_and_truncation() {
    let tok = InstrTokenizer::from_vocab(bert("vocab.txt")).unwrap();
    let s = tok.special();
    // bert-base-uncased: [PAD]=0 [UNK]=100 [CLS]=101 [SEP]=102 [MASK]=103.
    assert_eq!(
        (s.pad, s.unk, s.cls, s.sep, s.mask),
        (0, 100, 101, 102, 103)
    );
    assert_eq!(tok.vocab_size(), 30522);
    assert_eq!(tok.encode("").unwrap(), vec![101, 102]);
    let long = "turn left . ".repeat(300);
    let ids = tok.encode(&long).unwrap();
    assert_eq!(ids.len(), MAX_INSTR_LEN);
    assert_eq!((ids[0], ids[MAX_INSTR_LEN - 1]), (101, 102));
    let short = InstrTokenizer::from_vocab(bert("vocab.txt"))
        .unwrap()
        .with_max_len(5)
        .unwrap();
    let ids = short.encode(&long).unwrap();
    assert_eq!(
        ids,
        vec![
            101,
            tok.token_to_id("turn").unwrap(),
            tok.token_to_id("left").unwrap(),
            1012,
            102
        ]
    );
    assert_eq!(
        tok.decode(&tok.encode("Walk past the Café.").unwrap())
            .unwrap(),
        "walk past the cafe."
    );
}

#[test]
fn tokenizer_json_round_trip_gives_same_ids() {
    let tok = InstrTokenizer::from_vocab(bert("vocab.txt")).unwrap();
    let p = std::env::temp_dir().join(format!("vln-tok-{}.json", std::process::id()));
    tok.save_json(&p).unwrap();
    let back = InstrTokenizer::from_file(&p).unwrap();
    for (_, text, want) in cases() {
        assert_eq!(back.encode(&text).unwrap(), want, "{text:?}");
    }
    std::fs::remove_file(&p).unwrap();
}

#[test]
fn bad_vocab_names_the_file_and_token() {
    let dir = std::env::temp_dir().join(format!("vln-tok-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("vocab.txt");
    std::fs::write(&p, "[PAD]\n[UNK]\nhello\n").unwrap();
    let e = InstrTokenizer::from_vocab(&p).err().unwrap().to_string();
    assert!(
        e.contains("vocab.txt") && e.contains("[CLS]") && e.contains("missing"),
        "{e}"
    );
    let e = InstrTokenizer::from_vocab(dir.join("absent.txt"))
        .err()
        .unwrap();
    assert!(matches!(e, vln::Error::Io { .. }), "{e}");
    let j = dir.join("tokenizer.json");
    std::fs::write(&j, "{\"not\": \"a tokenizer\"}").unwrap();
    let e = InstrTokenizer::from_file(&j).err().unwrap().to_string();
    assert!(e.contains("tokenizer.json"), "{e}");
}
