//! The `cosmo` binary end to end: every subcommand's success path, checked
//! against the files and JSON it writes, and bad inputs (malformed, truncated
//! or empty JSON, missing files, unknown ids, wrong flags): usage errors exit
//! with clap's 2, data errors with another non-zero code, stderr names the
//! file (and key) at fault and never holds a panic. Run folders and outputs
//! are never overwritten by surprise: each rule has its test here.

use std::path::Path;

use serde_json::Value;

mod common;

use common::*;

// ------------------------------------------------------------ the commands

/// `cosmo score --json` of R2R predictions on a synthetic world's
/// val_unseen, its files named one by one.
fn score_by_files(world: &Path, preds: &Path) -> Value {
    ok(&[
        "score",
        "--task",
        "r2r",
        "--connectivity",
        &arg(&world.join("connectivity")),
        "--annotations",
        &arg(&world.join("R2R/R2R_val_unseen.json")),
        "--preds",
        &arg(preds),
        "--json",
    ])
    .json_line()
}

/// Every subcommand `cosmo --help` lists has a test in this file (this list;
/// `experiment`'s are in tests/experiment.rs) and a working `--help`, nested ones too. In a debug build clap checks
/// each command's definition as it builds it for parsing, so this also runs
/// `Command::debug_assert` on every subcommand (`Cli` itself is private to
/// the binary; `cargo test -p cosmo-cli --bin cosmo` asserts it whole).
#[test]
fn cli_is_well_formed() {
    let tested = [
        "info",
        "score",
        "env",
        "viz",
        "report",
        "synth",
        "baseline",
        "data",
        "demo",
        "train",
        "pretrain",
        "eval",
        "experiment",
        "bench",
    ];
    let help = ok(&["--help"]).stdout;
    let listed: Vec<&str> = help
        .split("Commands:")
        .nth(1)
        .expect("a Commands section")
        .lines()
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .collect();
    assert_eq!(listed, tested, "{help}");
    for c in tested {
        let h = ok(&[c, "--help"]).stdout;
        assert!(h.contains("Usage: cosmo"), "{c}: {h}");
    }
    ok(&["env", "candidates", "--help"]);
    ok(&["data", "check", "--help"]);
    usage(&["no-such-command"], "unrecognized subcommand");
    usage(&[], "Usage");
}

/// Every subcommand that parses flags, as its argv prefix.
const COMMANDS: [&[&str]; 13] = [
    &["info"],
    &["score"],
    &["env", "candidates"],
    &["viz"],
    &["report"],
    &["synth"],
    &["baseline"],
    &["data", "check"],
    &["demo"],
    &["train"],
    &["pretrain"],
    &["eval"],
    &["bench"],
];

/// The entries of `cosmo <cmd> -h`'s Arguments and Options sections as
/// (spec, help): `--task <TASK>` with its text, help on the same line or,
/// where clap puts it there, on the next, more indented one.
fn help_entries(cmd: &[&str]) -> Vec<(String, String)> {
    let mut argv = cmd.to_vec();
    argv.push("-h");
    let h = ok(&argv).stdout;
    let lines: Vec<&str> = h.lines().collect();
    let indent = |l: &str| l.len() - l.trim_start().len();
    let mut out = Vec::new();
    let mut section = "";
    for (i, l) in lines.iter().enumerate() {
        if !l.starts_with(' ') && l.ends_with(':') {
            section = l;
            continue;
        }
        let t = l.trim_start();
        let is_entry =
            !t.is_empty() && indent(l) <= 6 && (t.starts_with('-') || t.starts_with('['));
        if !matches!(section, "Options:" | "Arguments:") || !is_entry {
            continue;
        }
        let (spec, help) = match t.find("  ") {
            Some(k) => (&t[..k], t[k..].trim().to_string()),
            None => (
                t,
                lines
                    .get(i + 1)
                    .filter(|n| indent(n) > indent(l))
                    .map_or(String::new(), |n| n.trim().to_string()),
            ),
        };
        out.push((spec.to_string(), help));
    }
    assert!(!out.is_empty(), "cosmo {cmd:?} -h lists no options:\n{h}");
    out
}

/// `--help` documents every flag and positional, and every enumerated one
/// (a clap `ValueEnum`) lists its values, in `-h` and `--help` alike.
#[test]
fn every_flag_has_help_and_enumerated_flags_list_their_values() {
    for cmd in COMMANDS {
        for (spec, help) in help_entries(cmd) {
            assert!(
                !help.is_empty() && !help.starts_with('['),
                "cosmo {cmd:?}: `{spec}` has no help text (`{help}`)"
            );
        }
    }
    let tasks: &[&str] = &["r2r", "reverie"];
    let enums: [(&[&str], &str, &[&str]); 11] = [
        (&["score"], "--task", tasks),
        (&["viz"], "--task", tasks),
        (&["report"], "--task", tasks),
        (&["baseline"], "--task", tasks),
        (&["data", "check"], "--task", tasks),
        (
            &["baseline"],
            "--policy",
            &["random", "forward", "shortest-to-random", "oracle"],
        ),
        (&["info"], "--model", &["cosmo", "duet", "tiny"]),
        (&["bench"], "--only", &["text", "nav1", "nav8", "train8"]),
        (&["bench"], "[WHAT]", &["train"]),
        (&["train"], "--nan-policy", &["stop", "skip"]),
        (&["pretrain"], "--nan-policy", &["stop", "skip"]),
    ];
    for (cmd, flag, values) in enums {
        let entries = help_entries(cmd);
        let (_, help) = entries
            .iter()
            .find(|(spec, _)| spec.split([' ', ',']).any(|w| w == flag))
            .unwrap_or_else(|| panic!("cosmo {cmd:?} -h: no {flag}"));
        let listed = format!("[possible values: {}]", values.join(", "));
        assert!(
            help.contains(&listed),
            "cosmo {cmd:?} {flag}: `{help}` lacks {listed}"
        );
        let mut argv = cmd.to_vec();
        argv.push("--help");
        let long = ok(&argv).stdout;
        for v in values {
            assert!(
                long.contains(&format!("- {v}")) || long.contains(&listed),
                "cosmo {cmd:?} --help: {flag} value {v}\n{long}"
            );
        }
    }
    // Bad values of an enumerated flag, unknown flags and missing values are
    // usage errors (exit 2) on every command.
    usage(
        &["info", "--model", "gpt"],
        "[possible values: cosmo, duet, tiny]",
    );
    usage(
        &["baseline", "--policy", "teleport", "--data", "x"],
        "shortest-to-random",
    );
    usage(&["viz", "--task", "vln"], "invalid value 'vln'");
    usage(
        &["bench", "--only", "nav2"],
        "[possible values: text, nav1, nav8, train8]",
    );
    for cmd in COMMANDS {
        let mut argv = cmd.to_vec();
        argv.push("--no-such-flag");
        usage(&argv, "unexpected argument '--no-such-flag'");
    }
}

/// The one vocabulary in the help texts: datasets are `--data DIR` (with
/// the single-file overrides where a command reads files), what a command
/// writes is `--out`, results print with `--json`, and renamed flags are
/// hidden aliases (working, see the commands' tests, but not listed).
#[test]
fn one_vocabulary_for_data_outputs_and_json() {
    let flags = |cmd: &[&str]| -> Vec<String> {
        help_entries(cmd)
            .into_iter()
            .flat_map(|(spec, _)| {
                spec.split([' ', ','])
                    .filter(|w| w.starts_with("--"))
                    .map(str::to_string)
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let has = |cmd: &[&str], want: &[&str]| {
        let f = flags(cmd);
        for w in want {
            assert!(f.iter().any(|x| x == w), "cosmo {cmd:?}: no {w} in {f:?}");
        }
    };
    for cmd in [&["score"][..], &["viz"], &["report"]] {
        has(
            cmd,
            &[
                "--data",
                "--split",
                "--connectivity",
                "--annotations",
                "--bboxes",
            ],
        );
    }
    has(
        &["env", "candidates"],
        &["--data", "--connectivity", "--json"],
    );
    has(&["baseline"], &["--data", "--split", "--out", "--json"]);
    has(&["data", "check"], &["--data", "--json"]);
    for cmd in [
        &["viz"][..],
        &["report"],
        &["synth"],
        &["demo"],
        &["train"],
        &["pretrain"],
        &["eval"],
        &["score"],
        &["bench"],
    ] {
        has(cmd, &["--out"]);
    }
    for cmd in [&["synth"][..], &["demo"], &["train"], &["pretrain"]] {
        has(cmd, &["--force"]);
    }
    for cmd in COMMANDS {
        has(cmd, &["--json"]);
    }
    for (cmd, old) in [
        (&["score"][..], "--export"),
        (&["eval"], "--submit"),
        (&["bench"], "--export"),
    ] {
        assert!(
            !flags(cmd).iter().any(|f| f == old),
            "cosmo {cmd:?} lists the old {old}"
        );
    }
    // Old spellings still parse: a conflict is reported, not an unknown flag.
    usage(
        &["bench", "--export", "x", "--vs-torch", "--json"],
        "cannot be used with",
    );
    // demo and train name run folders alike, and say so.
    let demo = ok(&["demo", "--help"]).stdout;
    let train = ok(&["train", "--help"]).stdout;
    for h in [&demo, &train] {
        assert!(h.contains("OUT/<run.name>"), "{h}");
    }
}

#[test]
fn info_prints_the_model_and_refuses_unknown_models_and_bad_configs() {
    let j = ok(&["info", "--model", "tiny", "--json"]).json_line();
    assert!(j["parameters"].as_u64().unwrap() > 0, "{j}");
    assert!(j["macs"].as_u64().unwrap() > 0, "{j}");
    let table = ok(&["info", "--model", "tiny"]).stdout;
    assert!(table.contains(&j["parameters"].to_string()), "{table}");
    // The device: the CPU's model as /proc/cpuinfo has it, and the
    // backend's threads.
    let one = run_with(
        &["info", "--model", "tiny", "--json"],
        &[("RAYON_NUM_THREADS", "1")],
    );
    let device = one.json_line()["device"].as_str().unwrap().to_string();
    let model = read(Path::new("/proc/cpuinfo")).lines().find_map(|l| {
        l.strip_prefix("model name")?
            .split_once(':')
            .map(|(_, m)| m.trim().to_string())
    });
    if let Some(model) = model {
        assert_eq!(device, format!("CPU: {model} (1 thread)"));
    }
    assert!(table.contains("device                CPU: "), "{table}");
    usage(&["info", "--model", "bogus"], "invalid value 'bogus'");
    let t = Tmp::new("info");
    let missing = t.join("missing.toml");
    fails(&["info", "--config", &arg(&missing)], &["missing.toml"]);
    let bad = t.join("bad.toml");
    write(&bad, "preset = \"tiny\"\nno_such_key = 3\n");
    fails(
        &["info", "--config", &arg(&bad)],
        &["bad.toml", "no_such_key"],
    );
    write(&bad, "preset = \"tiny\"\nhidden = [");
    fails(&["info", "--config", &arg(&bad)], &["bad.toml"]);
    usage(&["info", "--json", "yes"], "unexpected argument");
}

#[test]
fn score_gives_the_metrics_and_never_overwrites_its_inputs() {
    let f = fixtures();
    let conn = arg(&f.join("connectivity"));
    let ann = arg(&f.join("r2r/R2R_val_unseen_subset.json"));
    let t = Tmp::new("score");
    let preds = t.join("preds.json");
    std::fs::copy(f.join("r2r/shortest_agent_subset.json"), &preds).unwrap();
    let p = arg(&preds);
    let (items, export) = (t.join("items.jsonl"), t.join("official.json"));
    let base = [
        "score",
        "--task",
        "r2r",
        "--connectivity",
        &conn,
        "--annotations",
        &ann,
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let j = ok(&strs(&with(&[
        "--preds",
        &p,
        "--json",
        "--per-item",
        &arg(&items),
        "--out",
        &arg(&export),
    ])))
    .json_line();
    assert_eq!(
        (j["sr"].as_f64(), j["spl"].as_f64()),
        (Some(100.0), Some(100.0)),
        "{j}"
    );
    assert_eq!(read(&items).lines().count(), 204);
    assert_eq!(read_json(&export).as_array().unwrap().len(), 204);
    // The old spelling of --out still works (a hidden alias for one release).
    let old = t.join("old.json");
    ok(&strs(&with(&["--preds", &p, "--export", &arg(&old)])));
    assert_eq!(read(&old), read(&export));

    // Outputs naming an input are refused, the input untouched (also
    // spelled another way).
    let before = std::fs::read(&preds).unwrap();
    let other = arg(&t.0.join(".").join("preds.json"));
    for flag in ["--out", "--per-item"] {
        fails(
            &strs(&with(&["--preds", &p, flag, &other])),
            &["preds.json", flag, "--preds"],
        );
    }
    fails(
        &strs(&with(&["--preds", &p, "--out", &ann])),
        &["--annotations"],
    );
    assert_eq!(std::fs::read(&preds).unwrap(), before);

    // Bad prediction files name themselves.
    let bad = t.join("bad.json");
    let text = String::from_utf8(before).unwrap();
    for body in [&text[..text.len() / 2], "", "{\"not\": \"a list\"}"] {
        write(&bad, body);
        fails(&strs(&with(&["--preds", &arg(&bad)])), &["bad.json"]);
    }
    write(
        &bad,
        r#"[{"instr_id": "no_such_0", "trajectory": [["x", 0, 0]]}]"#,
    );
    fails(
        &strs(&with(&["--preds", &arg(&bad)])),
        &["bad.json", "no_such_0"],
    );
    let missing = arg(&t.join("missing.json"));
    fails(&strs(&with(&["--preds", &missing])), &["missing.json"]);
    let bad_ann = t.join("bad_ann.json");
    write(&bad_ann, "[{\"path_id\": 1");
    fails(
        &[
            "score",
            "--task",
            "r2r",
            "--connectivity",
            &conn,
            "--annotations",
            &arg(&bad_ann),
            "--preds",
            &p,
        ],
        &["bad_ann.json"],
    );
    fails(
        &[
            "score",
            "--task",
            "reverie",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &p,
        ],
        &["--bboxes"],
    );
    usage(
        &["score", "--task", "vln", "--connectivity", &conn],
        "invalid value",
    );
    usage(&["score", "--task", "r2r"], "required");
}

#[test]
fn env_candidates_lists_neighbours_and_names_bad_scans() {
    let f = fixtures();
    let conn = arg(&f.join("connectivity"));
    let out = ok(&[
        "env",
        "candidates",
        "--connectivity",
        &conn,
        "--scan",
        "8194nk5LbLH",
        "--json",
    ]);
    let j: Value = serde_json::from_str(out.stdout.trim()).unwrap();
    let vps = j.as_object().unwrap();
    assert!(!vps.is_empty());
    let first = vps
        .values()
        .find_map(|c| c.as_array()?.first().cloned())
        .unwrap();
    for k in [
        "viewpoint",
        "view_index",
        "heading",
        "elevation",
        "distance",
    ] {
        assert!(first.get(k).is_some(), "{k}: {first}");
    }
    let lines = ok(&[
        "env",
        "candidates",
        "--connectivity",
        &conn,
        "--scan",
        "8194nk5LbLH",
    ])
    .stdout;
    let n: usize = vps.values().map(|c| c.as_array().unwrap().len()).sum();
    assert_eq!(lines.lines().count(), n);
    fails(
        &[
            "env",
            "candidates",
            "--connectivity",
            &conn,
            "--scan",
            "noSuchScan",
        ],
        &["noSuchScan"],
    );
    let t = Tmp::new("env");
    write(&t.join("conn/broken_connectivity.json"), "[{\"image_id\": ");
    fails(
        &[
            "env",
            "candidates",
            "--connectivity",
            &arg(&t.join("conn")),
            "--scan",
            "broken",
        ],
        &["broken_connectivity.json"],
    );
    usage(&["env", "candidates", "--scan", "x"], "--connectivity");
    usage(&["env", "neighbours"], "unrecognized subcommand");
}

#[test]
fn viz_and_report_draw_episodes_and_name_bad_ids() {
    let f = fixtures();
    let conn = arg(&f.join("connectivity"));
    let ann = arg(&f.join("r2r/R2R_val_unseen_subset.json"));
    let preds = arg(&f.join("r2r/shortest_agent_subset.json"));
    let t = Tmp::new("viz");
    let svg = t.join("map.svg");
    let first = read_json(&f.join("r2r/shortest_agent_subset.json"))[0]["instr_id"]
        .as_str()
        .unwrap()
        .to_string();
    let out = ok(&[
        "viz",
        "--connectivity",
        &conn,
        "--annotations",
        &ann,
        "--preds",
        &preds,
        "--instr-id",
        &first,
        "--out",
        &arg(&svg),
    ]);
    assert!(out.stdout.contains("success"), "{}", out.stdout);
    assert!(read(&svg).contains("<svg"));
    fails(
        &[
            "viz",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &preds,
            "--instr-id",
            "no_such_0",
            "--out",
            &arg(&svg),
        ],
        &["shortest_agent_subset.json", "no_such_0"],
    );
    let bad = t.join("bad.json");
    write(
        &bad,
        &format!(r#"[{{"instr_id": "{first}", "trajectory": [["nope", 0, 0]]}}]"#),
    );
    fails(
        &[
            "viz",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &arg(&bad),
            "--instr-id",
            &first,
            "--out",
            &arg(&svg),
        ],
        &["bad.json", "nope"],
    );
    let copy = t.join("preds.json");
    std::fs::copy(f.join("r2r/shortest_agent_subset.json"), &copy).unwrap();
    let before = read(&copy);
    fails(
        &[
            "viz",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--preds",
            &arg(&copy),
            "--instr-id",
            &first,
            "--out",
            &arg(&copy),
        ],
        &["--out", "--preds"],
    );
    assert_eq!(read(&copy), before);
    let dir = t.join("report");
    ok(&[
        "report",
        "--preds",
        &preds,
        "--connectivity",
        &conn,
        "--annotations",
        &ann,
        "--gallery",
        "1",
        "--out",
        &arg(&dir),
    ]);
    let html = read(&dir.join("index.html"));
    assert!(
        html.contains("shortest_agent_subset"),
        "report names its column"
    );
    let missing = arg(&t.join("missing.json"));
    fails(
        &[
            "report",
            "--preds",
            &missing,
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--out",
            &arg(&dir),
        ],
        &["missing.json"],
    );
    usage(
        &[
            "report",
            "--connectivity",
            &conn,
            "--annotations",
            &ann,
            "--out",
            "x",
        ],
        "--preds",
    );
}

#[test]
fn synth_writes_a_dataset_and_refuses_a_used_folder() {
    let t = Tmp::new("synth");
    let w = t.join("world");
    let out = synth(&w, 3);
    assert!(out.stdout.contains("3 scans"), "{}", out.stdout);
    for f in [
        "synth.json",
        "connectivity/scans.txt",
        "R2R/R2R_train.json",
        "features/views.hdf5",
    ] {
        assert!(w.join(f).is_file(), "{f}");
    }
    let conf = read_json(&w.join("synth.json"));
    assert_eq!(
        (conf["houses"].as_u64(), conf["seed"].as_u64()),
        (Some(3), Some(3))
    );

    // A used folder is refused and left as it was; --force writes into it.
    let scans = read(&w.join("connectivity/scans.txt"));
    let again = [
        "synth",
        "--out",
        &arg(&w),
        "--houses",
        "2",
        "--logit-dim",
        "0",
    ];
    fails(&again, &[&arg(&w), "folder is not empty", "--force"]);
    assert_eq!(read(&w.join("connectivity/scans.txt")), scans);
    let mut forced = again.to_vec();
    forced.extend(["--force", "--stats"]);
    let o = ok(&forced);
    assert_eq!(read_json(&w.join("synth.json"))["houses"].as_u64(), Some(2));
    // --stats says when it counts an earlier world's leftovers.
    assert!(o.stderr.contains("2 of them written now"), "{}", o.stderr);

    let file = t.join("file");
    write(&file, "x");
    fails(
        &["synth", "--out", &arg(&file), "--houses", "2"],
        &["exists and is not a folder"],
    );
    fails(
        &[
            "synth",
            "--out",
            &arg(&t.join("w768")),
            "--houses",
            "2",
            "--feature-dim",
            "16",
        ],
        &["feature_dim"],
    );
    usage(&["synth", "--out", "x", "--houses", "two"], "invalid value");
    usage(&["synth", "--houses", "2"], "--out");
}

#[test]
fn baseline_and_data_check_work_on_a_synthetic_folder() {
    let t = Tmp::new("baseline");
    let w = t.join("world");
    synth(&w, 3);
    let preds = t.join("preds.json");
    let out = ok(&[
        "baseline",
        "--policy",
        "shortest-to-random",
        "--data",
        &arg(&w),
        "--out",
        &arg(&preds),
    ]);
    let means = out.json_line();
    assert!(means["sr"].is_f64() && means["spl"].is_f64(), "{means}");
    let n = read_json(&w.join("R2R/R2R_val_unseen.json"))
        .as_array()
        .unwrap()
        .len();
    let written = read_json(&preds);
    assert!(n > 0);
    // One prediction per instruction.
    assert!(written.as_array().unwrap().len() >= n, "{written}");
    let o = ok(&["baseline", "--policy", "oracle", "--data", &arg(&w)]).json_line();
    assert_eq!(o["sr"].as_f64(), Some(100.0), "{o}");
    // The scorer agrees with the baseline's own means.
    let s = score_by_files(&w, &preds);
    assert_eq!(s["sr"], means["sr"]);

    // --out never overwrites the annotations it reads.
    let ann = w.join("R2R/R2R_val_unseen.json");
    let text = read(&ann);
    fails(
        &[
            "baseline",
            "--policy",
            "forward",
            "--data",
            &arg(&w),
            "--out",
            &arg(&ann),
        ],
        &["R2R_val_unseen.json", "--out", "annotations"],
    );
    assert_eq!(read(&ann), text);

    let check = ok(&["data", "check", "--task", "r2r", "--data", &arg(&w)]).stdout;
    assert!(check.contains("dataset check"), "{check}");
    ok(&["data", "check", "--task", "reverie", "--data", &arg(&w)]);

    // A truncated annotation file: the check fails naming it, and so does a baseline.
    write(&ann, &text[..text.len() / 2]);
    let c = fails(
        &["data", "check", "--task", "r2r", "--data", &arg(&w)],
        &["problem"],
    );
    assert!(c.stdout.contains("R2R_val_unseen.json"), "{}", c.stdout);
    fails(
        &["baseline", "--policy", "forward", "--data", &arg(&w)],
        &["R2R_val_unseen.json"],
    );
    write(&ann, "");
    fails(
        &["baseline", "--policy", "forward", "--data", &arg(&w)],
        &["R2R_val_unseen.json"],
    );
    fails(
        &[
            "baseline",
            "--policy",
            "forward",
            "--data",
            &arg(&t.join("nowhere")),
        ],
        &["nowhere"],
    );
    usage(
        &["baseline", "--policy", "teleport", "--data", "x"],
        "invalid value",
    );
    usage(&["data", "check", "--task", "r2r"], "--data");
}

/// `--data DIR` names the dataset on every command that reads one, each
/// single file overridable; `--json` ends stdout with one JSON object of the
/// figures the text shows.
#[test]
fn data_folder_and_json_on_every_reading_command() {
    let t = Tmp::new("vocabulary");
    let w = t.join("world");
    let d = arg(&w);
    // synth --json --stats: one line, the counts and the statistics.
    let o = synth_with(&w, 3, &["--stats", "--json"]);
    assert_eq!(o.stdout.lines().count(), 1, "{}", o.stdout);
    let j = o.json_line();
    assert_eq!(j["scans"].as_u64(), Some(3), "{j}");
    assert_eq!(j["stats"]["synthetic"]["scans"].as_u64(), Some(3), "{j}");
    assert!(j["r2r_paths"].as_u64().unwrap() > 0, "{j}");

    // baseline --json: the same JSON line as without it, alone.
    let preds = t.join("preds.json");
    let b = ok(&[
        "baseline",
        "--policy",
        "forward",
        "--data",
        &d,
        "--out",
        &arg(&preds),
        "--json",
    ]);
    assert_eq!(b.stdout.lines().count(), 1, "{}", b.stdout);
    let plain = ok(&["baseline", "--policy", "forward", "--data", &d]);
    assert!(plain.stdout.contains("| forward |"), "{}", plain.stdout);
    assert_eq!(plain.json_line(), b.json_line());
    let means = b.json_line();

    // score --data: the folder's connectivity and R2R_<split>.json, as if
    // named one by one; an override replaces the folder's file.
    let by_files = score_by_files(&w, &preds);
    let by_data = ok(&[
        "score",
        "--task",
        "r2r",
        "--data",
        &d,
        "--preds",
        &arg(&preds),
        "--json",
    ]);
    assert_eq!(by_data.json_line(), by_files);
    assert_eq!(by_data.json_line()["sr"], means["sr"]);
    let table = ok(&[
        "score",
        "--task",
        "r2r",
        "--data",
        &d,
        "--preds",
        &arg(&preds),
    ])
    .stdout;
    assert!(
        table.contains(&format!("{:.2}", means["sr"].as_f64().unwrap())),
        "{table}"
    );
    let overridden = ok(&[
        "score",
        "--task",
        "r2r",
        "--data",
        &d,
        "--split",
        "val_seen",
        "--annotations",
        &arg(&w.join("R2R/R2R_val_unseen.json")),
        "--preds",
        &arg(&preds),
        "--json",
    ]);
    assert_eq!(overridden.json_line(), by_files);
    // A split the folder lacks, a folder without connectivity, and an
    // output naming the --data annotations: data errors naming the file.
    fails(
        &[
            "score",
            "--task",
            "r2r",
            "--data",
            &d,
            "--split",
            "val_nowhere",
            "--preds",
            &arg(&preds),
        ],
        &["R2R_val_nowhere.json", "--annotations"],
    );
    fails(
        &[
            "score",
            "--task",
            "r2r",
            "--data",
            &arg(&t.join("nowhere")),
            "--preds",
            &arg(&preds),
        ],
        &["nowhere", "connectivity"],
    );
    let ann = w.join("R2R/R2R_val_unseen.json");
    let before = read(&ann);
    fails(
        &[
            "score",
            "--task",
            "r2r",
            "--data",
            &d,
            "--preds",
            &arg(&preds),
            "--out",
            &arg(&ann),
        ],
        &["R2R_val_unseen.json", "--out", "annotations"],
    );
    assert_eq!(read(&ann), before);
    // Without --data the files are required: a usage error.
    usage(
        &["score", "--task", "r2r", "--preds", &arg(&preds)],
        "--connectivity",
    );
    usage(
        &[
            "score",
            "--task",
            "r2r",
            "--connectivity",
            &d,
            "--preds",
            &arg(&preds),
        ],
        "--annotations",
    );

    // env candidates --data: the same table as --connectivity.
    let scan = read(&w.join("connectivity/scans.txt"))
        .lines()
        .next()
        .unwrap()
        .to_string();
    let e = ok(&["env", "candidates", "--data", &d, "--scan", &scan, "--json"]);
    let e2 = ok(&[
        "env",
        "candidates",
        "--connectivity",
        &arg(&w.join("connectivity")),
        "--scan",
        &scan,
        "--json",
    ]);
    assert_eq!(e.json_line(), e2.json_line());
    assert!(!e.json_line().as_object().unwrap().is_empty());

    // viz and report --data, with --json.
    let first = read_json(&preds)[0]["instr_id"]
        .as_str()
        .unwrap()
        .to_string();
    let svg = t.join("map.svg");
    let v = ok(&[
        "viz",
        "--data",
        &d,
        "--preds",
        &arg(&preds),
        "--instr-id",
        &first,
        "--out",
        &arg(&svg),
        "--json",
    ]);
    let vj = v.json_line();
    assert_eq!(vj["instr_id"].as_str(), Some(first.as_str()), "{vj}");
    assert!(
        vj["success"].is_boolean() && vj["metrics"].is_object(),
        "{vj}"
    );
    assert!(read(&svg).contains("<svg"));
    let text = ok(&[
        "viz",
        "--data",
        &d,
        "--preds",
        &arg(&preds),
        "--instr-id",
        &first,
        "--out",
        &arg(&svg),
    ])
    .stdout;
    let word = if vj["success"] == true {
        "success"
    } else {
        "failure"
    };
    assert!(
        text.contains(word) && text.contains(vj["outcome"].as_str().unwrap()),
        "{text} vs {vj}"
    );
    let rep = t.join("report");
    let r = ok(&[
        "report",
        "--preds",
        &arg(&preds),
        "--data",
        &d,
        "--gallery",
        "1",
        "--out",
        &arg(&rep),
        "--json",
    ])
    .json_line();
    assert_eq!(
        r["index"].as_str(),
        Some(arg(&rep.join("index.html")).as_str()),
        "{r}"
    );
    assert!(r["maps"].as_u64().unwrap() > 0, "{r}");
    assert!(rep.join("index.html").is_file());

    // data check --json: the findings, and the exit status still says
    // whether a run would fail.
    let c = ok(&["data", "check", "--task", "r2r", "--data", &d, "--json"]).json_line();
    assert_eq!(
        (c["ok"].as_bool(), c["errors"].as_u64()),
        (Some(true), Some(0)),
        "{c}"
    );
    assert!(!c["findings"].as_array().unwrap().is_empty(), "{c}");
    write(&ann, &before[..before.len() / 2]);
    let bad = fails(
        &["data", "check", "--task", "r2r", "--data", &d, "--json"],
        &["problem"],
    );
    let c = bad.json_line();
    assert_eq!(c["ok"].as_bool(), Some(false), "{c}");
    assert!(
        c["findings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["level"] == "error"
                && f["area"].as_str().unwrap().contains("R2R_val_unseen.json")),
        "{c}"
    );
}

// ------------------------------------------- training, run folders, eval

#[test]
fn train_refuses_a_used_run_folder_unless_resume_or_force() {
    let t = Tmp::new("train");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 0, 2, 5));
    let c = arg(&cfg);
    let first = ok(&["train", "--config", &c, "--quiet"]);
    assert!(
        first.stdout.contains("finetune: 2 steps"),
        "{}",
        first.stdout
    );
    let log = out.join("log.jsonl");
    assert_eq!(steps_of(&log, "finetune"), [1, 2]);
    assert!(records(&log)
        .iter()
        .any(|r| r["eval"] == true && r["val_unseen"]["sr"].is_f64()));
    // The weights file is the one the manifest names (its name carries a hash).
    let weights_name = read_json(&out.join("last.json"))["model"]["name"]
        .as_str()
        .expect("the manifest names its weights file")
        .to_string();
    assert!(weights_name.ends_with(".safetensors"), "{weights_name}");
    for f in [
        "config.toml",
        "last.json",
        &weights_name,
        "best.json",
        "world/synth.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert_eq!(
        read_json(&out.join("last.json"))["state"]["step"].as_u64(),
        Some(2)
    );

    // Again without a flag: refused, saying which flag does what; nothing touched.
    let before = snapshot(&out);
    fails(
        &["train", "--config", &c],
        &[&arg(&out), "holds a run", "--resume", "--force"],
    );
    assert_eq!(snapshot(&out), before);

    // Resuming a finished run: nothing left to do, the log as it was.
    let r = ok(&["train", "--config", &c, "--resume", "--quiet"]);
    assert!(r.stdout.contains("finetune: 0 steps"), "{}", r.stdout);
    assert_eq!(steps_of(&log, "finetune"), [1, 2]);

    // Resuming with another config: refused naming the key; nothing touched.
    let changed = t.join("changed.toml");
    write(&changed, &preset(&out, 0, 3, 5));
    let before = snapshot(&out);
    fails(
        &["train", "--config", &arg(&changed), "--resume"],
        &["config.toml", "finetune.steps", "--force"],
    );
    assert_eq!(snapshot(&out), before);

    // A corrupt checkpoint: refused before the log or config is touched (a
    // resumed run drops the log's records past its checkpoint, here step 3).
    let mut text = read(&log);
    text.push_str("{\"phase\": \"finetune\", \"step\": 3, \"loss\": 1.0}\n");
    write(&log, &text);
    let manifest = out.join("last.json");
    let m = read(&manifest);
    write(&manifest, &m[..m.len() / 2]);
    let before = snapshot(&out);
    fails(&["train", "--config", &c, "--resume"], &["last.json"]);
    assert_eq!(snapshot(&out), before);
    let weights = out.join(&weights_name);
    write(&manifest, &m);
    let w = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &w[..w.len() - 8]).unwrap();
    let before = snapshot(&out);
    fails(
        &["train", "--config", &c, "--resume"],
        &[&weights_name, "truncated"],
    );
    assert_eq!(snapshot(&out), before);
    assert_eq!(steps_of(&log, "finetune"), [1, 2, 3]);

    // --force starts over: a new run with the changed config and world.
    write(&changed, &preset(&out, 0, 3, 6));
    ok(&["train", "--config", &arg(&changed), "--force", "--quiet"]);
    assert_eq!(steps_of(&log, "finetune"), [1, 2, 3]);
    assert_eq!(
        read_json(&out.join("world/synth.json"))["houses"].as_u64(),
        Some(6)
    );
    assert_eq!(
        read_json(&out.join("last.json"))["state"]["step"].as_u64(),
        Some(3)
    );
    usage(
        &["train", "--config", &c, "--resume", "--force"],
        "cannot be used with",
    );
}

#[test]
fn resume_needs_a_checkpoint_and_writes_nothing_without_one() {
    let t = Tmp::new("resume_nothing");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 0, 1, 5));
    let c = arg(&cfg);
    fails(
        &["train", "--config", &c, "--resume"],
        &[&arg(&out), "nothing to resume", "last.json"],
    );
    assert!(!out.exists(), "a refused resume creates nothing");

    // A run killed before its first checkpoint: config and log, no checkpoint.
    write(&out.join("config.toml"), "# stale\n");
    write(
        &out.join("log.jsonl"),
        "{\"phase\": \"finetune\", \"step\": 1, \"loss\": 1.0}\n",
    );
    let before = snapshot(&out);
    fails(
        &["train", "--config", &c],
        &["holds a run", "config.toml", "log.jsonl"],
    );
    fails(
        &["train", "--config", &c, "--resume"],
        &[
            "nothing to resume",
            "stopped before its first checkpoint",
            "--force",
        ],
    );
    fails(
        &["pretrain", "--config", &c],
        &["pretrain.steps", "tiny.toml"],
    );
    assert_eq!(snapshot(&out), before);
    ok(&["train", "--config", &c, "--force", "--quiet"]);
    assert_eq!(steps_of(&out.join("log.jsonl"), "finetune"), [1]);
    assert!(!read(&out.join("config.toml")).contains("stale"));

    // Bad presets name the file (and key); wrong flags are usage errors.
    let bad = t.join("bad.toml");
    write(&bad, "[run]\nname = \"x\"\nbogus = 1\n");
    fails(&["train", "--config", &arg(&bad)], &["bad.toml", "bogus"]);
    write(&bad, "[run\n");
    fails(&["train", "--config", &arg(&bad)], &["bad.toml"]);
    fails(
        &["train", "--config", &arg(&t.join("none.toml"))],
        &["none.toml"],
    );
    usage(&["train"], "--config");
    usage(
        &["train", "--config", &c, "--resmue"],
        "unexpected argument",
    );
}

#[test]
fn pretrain_then_train_resume_continues_and_pretrain_never_clobbers_a_run() {
    let t = Tmp::new("pretrain");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 2, 1, 5));
    let c = arg(&cfg);
    let p = ok(&["pretrain", "--config", &c, "--quiet"]);
    assert!(p.stdout.contains("pretrain: 2 steps"), "{}", p.stdout);
    let log = out.join("log.jsonl");
    assert_eq!(steps_of(&log, "pretrain"), [1, 2]);
    assert!(steps_of(&log, "finetune").is_empty());
    assert_eq!(
        read_json(&out.join("pretrain_last.json"))["state"]["phase"],
        "pretrain"
    );

    let before = snapshot(&out);
    fails(
        &["pretrain", "--config", &c],
        &["holds a run", "--resume", "--force"],
    );
    fails(&["train", "--config", &c], &["holds a run"]);
    assert_eq!(snapshot(&out), before);

    // train --resume fine-tunes from the pretraining checkpoint.
    let r = ok(&["train", "--config", &c, "--resume", "--quiet"]);
    assert!(r.stdout.contains("finetune: 1 steps"), "{}", r.stdout);
    assert_eq!(steps_of(&log, "pretrain"), [1, 2]);
    assert_eq!(steps_of(&log, "finetune"), [1]);

    // pretrain in the finished run: refused, the shared log kept.
    let before = snapshot(&out);
    fails(&["pretrain", "--config", &c], &["holds a run"]);
    let again = ok(&["pretrain", "--config", &c, "--resume", "--quiet"]);
    assert!(
        again.stdout.contains("pretrain: 0 steps"),
        "{}",
        again.stdout
    );
    assert_eq!(snapshot(&out), before);

    // pretrain --resume without a pretraining checkpoint.
    std::fs::remove_file(out.join("pretrain_last.json")).unwrap();
    fails(
        &["pretrain", "--config", &c, "--resume"],
        &["nothing to resume", "pretrain_last.json"],
    );
    let j = ok(&["pretrain", "--config", &c, "--force", "--quiet", "--json"]);
    assert_eq!(j.stdout.lines().count(), 1, "{}", j.stdout);
    let j = j.json_line();
    assert_eq!(j["pretrain"]["steps"].as_u64(), Some(2), "{j}");
    assert!(
        j["pretrain"]["samples_per_s"].as_f64().unwrap() > 0.0,
        "{j}"
    );
    assert_eq!(
        j["checkpoint"].as_str(),
        Some(arg(&out.join("pretrain_last")).as_str()),
        "{j}"
    );
    assert_eq!(steps_of(&log, "pretrain"), [1, 2]);
    assert!(
        !out.join("last.json").exists(),
        "--force starts the whole run over"
    );
}

/// `train --out DIR` puts the run in DIR/<run.name>, the naming `demo
/// --out DIR` gives its agents; `--json` ends with the figures; `eval` of
/// its checkpoint uses that run's world, and `pretrain --out` claims the
/// same folder.
#[test]
fn train_out_names_the_run_folder_as_demo_does() {
    let t = Tmp::new("train_out");
    let preset_dir = t.join("preset_dir");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&preset_dir, 1, 1, 5));
    let c = arg(&cfg);
    let runs = t.join("runs");
    let o = ok(&[
        "train",
        "--config",
        &c,
        "--out",
        &arg(&runs),
        "--quiet",
        "--json",
    ]);
    assert_eq!(o.stdout.lines().count(), 1, "{}", o.stdout);
    let j = o.json_line();
    let run = runs.join("tiny");
    assert_eq!(j["run_folder"].as_str(), Some(arg(&run).as_str()), "{j}");
    assert_eq!(j["finetune"]["steps"].as_u64(), Some(1), "{j}");
    assert_eq!(j["pretrain"]["steps"].as_u64(), Some(1), "{j}");
    let ev = &j["evals"][0];
    assert_eq!(
        (ev["split"].as_str(), ev["task"].as_str()),
        (Some("val_unseen"), Some("r2r")),
        "{j}"
    );
    assert!(
        ev["sr"].is_f64() && ev["episodes"].as_u64().unwrap() > 0,
        "{j}"
    );
    for f in [
        "config.toml",
        "last.json",
        "best.json",
        "log.jsonl",
        "world/synth.json",
    ] {
        assert!(run.join(f).is_file(), "{f}");
    }
    assert!(
        !preset_dir.exists(),
        "--out replaces the preset's run.out_dir"
    );
    // The text output names the same folder.
    fails(
        &["train", "--config", &c, "--out", &arg(&runs)],
        &[&arg(&run), "holds a run"],
    );
    fails(
        &["pretrain", "--config", &c, "--out", &arg(&runs)],
        &[&arg(&run), "holds a run"],
    );
    // eval of the run's checkpoint: its own world, not the preset's folder.
    let e = ok(&[
        "eval",
        "--config",
        &c,
        "--checkpoint",
        &arg(&run.join("best")),
        "--json",
    ])
    .json_line();
    assert_eq!(e["episodes"], ev["episodes"], "{e}");
    assert!(
        !preset_dir.exists(),
        "eval reads the checkpoint's run folder"
    );
    let r = ok(&[
        "train",
        "--config",
        &c,
        "--out",
        &arg(&runs),
        "--resume",
        "--quiet",
    ]);
    assert!(r.stdout.contains("finetune: 0 steps"), "{}", r.stdout);
    assert!(
        r.stdout
            .contains(&format!("checkpoints: {}/last.*", arg(&run))),
        "{}",
        r.stdout
    );
}

#[test]
fn eval_scores_a_checkpoint_on_the_run_world_only() {
    let t = Tmp::new("eval");
    let out = t.join("run");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&out, 0, 1, 5));
    let c = arg(&cfg);
    ok(&["train", "--config", &c, "--quiet"]);
    let best = arg(&out.join("best"));
    let sub = t.join("submit.json");
    let e = ok(&[
        "eval",
        "--config",
        &c,
        "--checkpoint",
        &best,
        "--out",
        &arg(&sub),
    ]);
    assert!(e.stdout.contains("val_unseen"), "{}", e.stdout);
    let n = read_json(&out.join("world/R2R/R2R_val_unseen.json"))
        .as_array()
        .unwrap()
        .len();
    let preds = read_json(&sub);
    assert_eq!(preds.as_array().unwrap().len(), n);
    assert!(preds[0]["instr_id"].is_string() && preds[0]["trajectory"].is_array());
    // The old spelling --submit still works; --json ends with the figures.
    let old = t.join("old.json");
    let j = ok(&[
        "eval",
        "--config",
        &c,
        "--checkpoint",
        &best,
        "--submit",
        &arg(&old),
        "--json",
    ]);
    assert_eq!(read(&old), read(&sub));
    assert_eq!(j.stdout.lines().count(), 1, "{}", j.stdout);
    let j = j.json_line();
    assert_eq!(
        (j["split"].as_str(), j["task"].as_str()),
        (Some("val_unseen"), Some("r2r")),
        "{j}"
    );
    assert_eq!(j["episodes"].as_u64(), Some(n as u64), "{j}");
    assert!(j["sr"].is_f64() && j["spl"].is_f64(), "{j}");
    assert_eq!(j["predictions"].as_str(), Some(arg(&old).as_str()), "{j}");
    let text = e.stdout.lines().next().unwrap().to_string();
    assert!(
        text.contains(&format!("SR {:.1}", j["sr"].as_f64().unwrap())),
        "{text} vs {j}"
    );
    ok(&[
        "eval",
        "--config",
        &c,
        "--checkpoint",
        &format!("{best}.json"),
        "--split",
        "val_seen",
    ]);

    // A preset whose world differs is refused; the run's world is kept.
    let world = snapshot(&out.join("world"));
    let other = t.join("other.toml");
    write(&other, &preset(&out, 0, 1, 7));
    fails(
        &["eval", "--config", &arg(&other), "--checkpoint", &best],
        &["synth.json", "houses", "config: 7"],
    );
    assert_eq!(snapshot(&out.join("world")), world);

    // --out never overwrites an input.
    let before = read(&cfg);
    fails(
        &["eval", "--config", &c, "--checkpoint", &best, "--out", &c],
        &["--out", "--config"],
    );
    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &best,
            "--out",
            &format!("{best}.json"),
        ],
        &["--checkpoint"],
    );
    assert_eq!(read(&cfg), before);

    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &arg(&out.join("nope")),
        ],
        &["nope.json"],
    );
    let manifest = out.join("best.json");
    write(&manifest, "{\"format\": \"cosmo-checkpoint\"");
    fails(
        &["eval", "--config", &c, "--checkpoint", &best],
        &["best.json"],
    );
    write(&manifest, "");
    fails(
        &["eval", "--config", &c, "--checkpoint", &best],
        &["best.json"],
    );
    fails(
        &[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &arg(&out.join("last")),
            "--split",
            "val_nowhere",
        ],
        &["val_nowhere"],
    );
    usage(&["eval", "--config", &c], "--checkpoint");
}

#[test]
fn bench_times_a_tiny_preset() {
    let t = Tmp::new("bench");
    let cfg = t.join("tiny.toml");
    write(&cfg, &preset(&t.join("run"), 1, 1, 5));
    let j = ok(&[
        "bench",
        "train",
        "--config",
        &arg(&cfg),
        "--steps",
        "1",
        "--json",
    ])
    .json_line();
    assert_eq!(j["config"], "tiny");
    assert!(j["finetune_samples_per_s"].as_f64().unwrap() > 0.0, "{j}");
    assert!(j["pretrain_samples_per_s"].as_f64().unwrap() > 0.0, "{j}");
    assert!(!t.join("run").exists(), "bench writes no run folder");
    usage(&["bench", "--only", "bogus"], "invalid value 'bogus'");
    fails(
        &["bench", "train", "--config", &arg(&t.join("none.toml"))],
        &["none.toml"],
    );
    usage(&["bench", "fly"], "invalid value");
}

/// The quick demo's folder is its own (`runs/demo-quick`), and earlier
/// runs of its agents are refused as they are, before any work.
#[test]
fn demo_refuses_earlier_runs_without_force() {
    let t = Tmp::new("demo_refuse");
    let out = t.join("demo");
    write(&out.join("demo_duet/config.toml"), "# an earlier run\n");
    write(&out.join("demo_duet/best.json"), "{}");
    let before = snapshot(&out.join("demo_duet"));
    let o = arg(&out);
    fails(
        &["demo", "--quick", "--quiet", "--out", &o],
        &[
            "demo_duet",
            "holds a run",
            "config.toml, best.json",
            "--force",
        ],
    );
    assert_eq!(snapshot(&out.join("demo_duet")), before);
    assert!(
        !out.join("demo_cosmo").exists(),
        "a refused demo writes nothing"
    );
    let help = ok(&["demo", "--help"]).stdout;
    assert!(help.contains("runs/demo-quick"), "{help}");
    usage(&["demo", "--quick", "--out"], "a value is required");
    usage(&["demo", "--quick", "--steps", "3"], "unexpected argument");
}

/// The quick demo end to end: both agents' runs and predictions, the JSON
/// line; stale runs replaced with --force and refused after.
#[test]
#[ignore = "about 4 minutes in a debug build (cargo test -p cosmo-cli --test cli -- --ignored)"]
fn demo_quick_trains_both_agents_and_replaces_old_runs_with_force() {
    let t = Tmp::new("demo");
    let out = t.join("demo");
    write(&out.join("demo_cosmo/config.toml"), "# an earlier run\n");
    write(&out.join("demo_cosmo/best.json"), "{}");
    let o = arg(&out);
    let run = ok(&["demo", "--quick", "--quiet", "--out", &o, "--force"]);
    let j = run.json_line();
    for k in ["cosmo", "duet"] {
        assert!(j[k]["sr"].is_f64(), "{k}: {j}");
    }
    assert!(j["baselines"]["random"]["sr"].is_f64(), "{j}");
    assert!(run.stdout.contains("| COSMO |"), "{}", run.stdout);
    for agent in ["demo_cosmo", "demo_duet"] {
        let preds = read_json(&out.join(agent).join("val_unseen_predictions.json"));
        assert!(!preds.as_array().unwrap().is_empty(), "{agent}");
        assert!(out.join(agent).join("last.json").is_file(), "{agent}");
        assert!(out.join(agent).join("loss.png").is_file(), "{agent}");
    }
    assert_ne!(
        read(&out.join("demo_cosmo/config.toml")),
        "# an earlier run\n"
    );
    fails(
        &["demo", "--quick", "--quiet", "--out", &o],
        &["holds a run"],
    );
}

#[test]
fn device_flags_are_checked_before_anything_is_written() {
    usage(&["info", "--device", "cuda"], "unknown device `cuda`");
    usage(
        &["train", "--config", "x.toml", "--device", "vulkan:x"],
        "vulkan:cpu",
    );
    let t = Tmp::new("device");
    let cfg = t.join("tiny.toml");
    let run = t.join("run");
    let text = preset(&run, 0, 1, 4).replace("seed = 3\n", "seed = 3\ndevice = \"tpu\"\n");
    write(&cfg, &text);
    fails(
        &["train", "--config", &arg(&cfg)],
        &["tiny.toml", "run.device", "unknown device `tpu`"],
    );
    assert!(!run.exists(), "nothing written for a bad device");
}

/// `--precision` and `run.precision` are checked before anything is
/// written; a run trained in bf16 records it in its config, resumes at
/// another precision, and its checkpoint evaluates at any.
#[test]
fn precision_flags_are_checked_first_and_recorded() {
    usage(
        &["train", "--config", "x.toml", "--precision", "fp16"],
        "unknown precision `fp16`: expected f32, f16 or bf16",
    );
    usage(
        &["bench", "--precision", "half"],
        "unknown precision `half`",
    );
    fails(
        &["bench", "--vs-torch", "--precision", "f16"],
        &["--vs-torch compares f32"],
    );
    let t = Tmp::new("precision");
    let cfg = t.join("tiny.toml");
    let run = t.join("run");
    let bad = preset(&run, 0, 1, 4).replace("seed = 3\n", "seed = 3\nprecision = \"f8\"\n");
    write(&cfg, &bad);
    fails(
        &["train", "--config", &arg(&cfg)],
        &["tiny.toml", "run.precision", "unknown precision `f8`"],
    );
    assert!(!run.exists(), "nothing written for a bad precision");
    write(&cfg, &preset(&run, 0, 2, 4));
    let c = arg(&cfg);
    let j = ok(&[
        "train",
        "--config",
        &c,
        "--precision",
        "bf16",
        "--quiet",
        "--json",
    ])
    .json_line();
    assert_eq!(j["finetune"]["steps"], 2, "{j}");
    let saved = read(&run.join("config.toml"));
    assert!(saved.contains(r#"precision = "bf16""#), "{saved}");
    let ckpt = arg(&run.join("last"));
    for p in ["f32", "f16", "bf16"] {
        let e = ok(&[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &ckpt,
            "--precision",
            p,
            "--json",
        ])
        .json_line();
        assert!(e["sr"].is_number(), "{p}: {e}");
    }
    ok(&[
        "train",
        "--config",
        &c,
        "--resume",
        "--precision",
        "f32",
        "--quiet",
    ]);
}

/// `--devices` trains data-parallel and the run folder's config records the
/// list; a list the batch cannot be split over is an error naming the file
/// and the key before anything is written; `--device` and `--devices`
/// exclude each other.
#[test]
fn train_devices_split_each_batch_and_are_checked_first() {
    usage(
        &[
            "train",
            "--config",
            "x.toml",
            "--device",
            "cpu",
            "--devices",
            "cpu,cpu",
        ],
        "cannot be used with",
    );
    fails(
        &["bench", "--only", "nav1", "--devices", "cpu,cpu"],
        &["use them with `cosmo bench train`"],
    );
    let t = Tmp::new("devices");
    let cfg = t.join("tiny.toml");
    let run = t.join("run");
    write(&cfg, &preset(&run, 1, 2, 4));
    let c = arg(&cfg);
    fails(
        &["train", "--config", &c, "--devices", "cpu,cpu,cpu"],
        &[
            "tiny.toml",
            "finetune.batch (with --devices)",
            "at least one row per device of run.devices (3)",
        ],
    );
    assert!(
        !run.exists(),
        "nothing written for a batch too small to split"
    );
    let j = ok(&[
        "train",
        "--config",
        &c,
        "--devices",
        "cpu,cpu",
        "--quiet",
        "--json",
    ])
    .json_line();
    assert_eq!(j["finetune"]["steps"], 2, "{j}");
    let saved = read(&run.join("config.toml"));
    assert!(saved.contains(r#"devices = ["cpu", "cpu"]"#), "{saved}");
}

/// Without `--features gpu` a GPU device is an error naming the feature and
/// the packages, from every command that computes, before a run folder is
/// claimed.
#[cfg(not(feature = "gpu"))]
#[test]
fn a_gpu_device_needs_the_gpu_build() {
    let needles = [
        "device `vulkan:cpu`",
        "--features gpu",
        "mesa-vulkan-drivers",
    ];
    fails(
        &["info", "--model", "tiny", "--device", "vulkan:cpu"],
        &needles,
    );
    fails(
        &["bench", "--only", "nav1", "--device", "vulkan:cpu"],
        &needles,
    );
    let t = Tmp::new("device_gpu");
    let cfg = t.join("tiny.toml");
    let run = t.join("run");
    write(&cfg, &preset(&run, 0, 1, 4));
    fails(
        &["train", "--config", &arg(&cfg), "--device", "vulkan:cpu"],
        &needles,
    );
    assert!(
        !run.exists(),
        "nothing written for a device that cannot open"
    );
    let vk = preset(&run, 0, 1, 4).replace("seed = 3\n", "seed = 3\ndevice = \"vulkan:cpu\"\n");
    write(&cfg, &vk);
    fails(&["train", "--config", &arg(&cfg)], &needles);
    // --device cpu overrides the preset's run.device.
    ok(&[
        "train",
        "--config",
        &arg(&cfg),
        "--device",
        "cpu",
        "--quiet",
    ]);
    assert!(run.join("last.json").is_file());
}

/// The adapters `vulkaninfo --summary` lists, each (deviceName, deviceType):
/// the oracle of what a Vulkan device is. Empty without vulkan-tools.
#[cfg(feature = "gpu")]
fn vulkan_adapters() -> Vec<(String, String)> {
    let Ok(out) = std::process::Command::new("vulkaninfo")
        .arg("--summary")
        .output()
    else {
        return Vec::new();
    };
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let field = |l: &str, key: &str| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == key).then(|| v.trim().to_string())
    };
    let names = text.lines().filter_map(|l| field(l, "deviceName"));
    let types = text.lines().filter_map(|l| field(l, "deviceType"));
    names.zip(types).collect()
}

/// A Vulkan device names its adapter as the driver does, and one that is
/// not there is an error listing those that are, never cubecl's panic:
/// plain `vulkan` does not fall back on a software driver, `vulkan:N`
/// counts discrete GPUs, and a loader that finds no driver says what to
/// install. Nothing is written for a device that does not open.
#[cfg(feature = "gpu")]
#[test]
fn a_vulkan_device_names_its_adapter_and_a_missing_one_lists_those_there_are() {
    let adapters = vulkan_adapters();
    let software = adapters
        .iter()
        .find(|(_, ty)| ty.contains("CPU"))
        .map(|(name, _)| name.clone());
    let j = ok(&[
        "info",
        "--model",
        "tiny",
        "--device",
        "vulkan:cpu",
        "--json",
    ])
    .json_line();
    let named = j["device"].as_str().unwrap();
    assert!(named.contains("software driver on the CPU"), "{named}");
    if let Some(name) = &software {
        assert!(
            named.starts_with(name.as_str()),
            "{named} vs vulkaninfo's {name}"
        );
    }
    let quiet = |o: &Out| {
        assert!(!o.stderr.contains("panicked"), "{}", o.stderr);
    };
    let there = software.clone().unwrap_or_default();
    quiet(&fails(
        &["info", "--model", "tiny", "--device", "vulkan:7"],
        &["device `vulkan:7`", "no discrete GPU number 7", &there],
    ));
    if adapters.iter().all(|(_, ty)| ty.contains("CPU")) {
        let needles = [
            "device `vulkan`",
            "no GPU, only a software driver",
            "vulkan:cpu",
            &there,
        ];
        quiet(&fails(
            &["info", "--model", "tiny", "--device", "vulkan"],
            &needles,
        ));
        let t = Tmp::new("device_software");
        let cfg = t.join("tiny.toml");
        let run = t.join("run");
        write(&cfg, &preset(&run, 0, 1, 4));
        let train = ["train", "--config", &arg(&cfg), "--device", "vulkan"];
        quiet(&fails(&train, &needles));
        assert!(
            !run.exists(),
            "nothing written for a device that does not open"
        );
    }
    let none = run_with(
        &["info", "--model", "tiny", "--device", "vulkan:cpu"],
        &[("VK_DRIVER_FILES", "/nonexistent/icd.json")],
    );
    assert_eq!(none.code, 1, "{}", none.stderr);
    quiet(&none);
    for needle in ["no adapter at all", "libvulkan1", "VK_DRIVER_FILES"] {
        assert!(
            none.stderr.contains(needle),
            "`{needle}` not in {}",
            none.stderr
        );
    }
}

/// A device without a half type's arithmetic refuses that precision by
/// name before anything is written: lavapipe has f16's, not bf16's.
#[cfg(feature = "gpu")]
#[test]
fn a_device_without_bf16_refuses_precision_bf16() {
    let needles = ["vulkan:cpu", "no bf16 arithmetic", "use f16 or f32"];
    fails(
        &[
            "bench",
            "--only",
            "nav1",
            "--device",
            "vulkan:cpu",
            "--precision",
            "bf16",
        ],
        &needles,
    );
    let t = Tmp::new("device_bf16");
    let cfg = t.join("tiny.toml");
    let run = t.join("run");
    write(&cfg, &preset(&run, 0, 1, 4));
    let train = [
        "train",
        "--config",
        &arg(&cfg),
        "--device",
        "vulkan:cpu",
        "--precision",
        "bf16",
    ];
    let o = fails(&train, &needles);
    assert!(o.stderr.contains("run.precision"), "{}", o.stderr);
    assert!(
        !run.exists(),
        "nothing written for a precision the device lacks"
    );
}

/// Without `--features torch` a LibTorch device is an error naming the
/// feature and the PyTorch it links.
#[cfg(not(feature = "torch"))]
#[test]
fn a_torch_device_needs_the_torch_build() {
    fails(
        &["info", "--model", "tiny", "--device", "torch:cuda"],
        &["device `torch:cuda:0`", "--features torch", "PyTorch 2.9.0"],
    );
}

/// The device of the device tests: `COSMO_TEST_DEVICE`, else lavapipe
/// (`vulkan:cpu`) in a `gpu` build and LibTorch's CPU (`torch`) in a
/// `torch`-only one.
#[cfg(any(feature = "gpu", feature = "torch"))]
fn test_device() -> String {
    let fallback = if cfg!(feature = "gpu") {
        "vulkan:cpu"
    } else {
        "torch"
    };
    std::env::var("COSMO_TEST_DEVICE").unwrap_or_else(|_| fallback.into())
}

/// A command that computed on a device exits 0 every time. On lavapipe 10%
/// to 33% of exits crashed after the output was written (exit handlers
/// tearing down LLVM under the driver's shader-compiling threads) until the
/// CLI waited for its devices before exiting (`cosmo::device::settle`);
/// without the wait, twenty runs all pass by chance at most one time in eight.
#[cfg(any(feature = "gpu", feature = "torch"))]
#[test]
fn device_work_is_finished_before_the_process_exits() {
    let device = test_device();
    for _ in 0..20 {
        ok(&["info", "--model", "tiny", "--json", "--device", &device]);
    }
}

/// With `--features gpu` (CI: on lavapipe, `COSMO_TEST_DEVICE=vulkan:cpu`)
/// or `--features torch` (`COSMO_TEST_DEVICE=torch`): the CLI trains on the
/// device, and its checkpoint evaluates to the same scores on the CPU.
#[cfg(any(feature = "gpu", feature = "torch"))]
#[test]
fn train_on_the_gpu_then_evaluate_on_either_device() {
    let device = test_device();
    let info = |d: &str| ok(&["info", "--model", "tiny", "--json", "--device", d]).json_line();
    assert_eq!(info(&device)["parameters"], info("cpu")["parameters"]);
    let t = Tmp::new("device_train");
    let cfg = t.join("tiny.toml");
    let run = t.join("run");
    write(&cfg, &preset(&run, 1, 2, 4));
    let c = arg(&cfg);
    let j = ok(&[
        "train", "--config", &c, "--device", &device, "--quiet", "--json",
    ])
    .json_line();
    assert_eq!(j["finetune"]["steps"], 2, "{j}");
    let ckpt = arg(&run.join("last"));
    let eval = |d: &str| {
        ok(&[
            "eval",
            "--config",
            &c,
            "--checkpoint",
            &ckpt,
            "--device",
            d,
            "--json",
        ])
        .json_line()
    };
    let (on_gpu, on_cpu) = (eval(&device), eval("cpu"));
    for k in ["sr", "spl", "osr", "ne"] {
        assert_eq!(on_gpu[k], on_cpu[k], "{k}: {on_gpu} vs {on_cpu}");
    }
    // The run resumes on the other device (run.device is not part of the
    // config a resume must match).
    ok(&[
        "train", "--config", &c, "--resume", "--device", "cpu", "--quiet",
    ]);
}
