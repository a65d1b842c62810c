//! Grouping episodes for the report's breakdowns: instruction length in
//! words (the COSMO paper's Figure 4 buckets) and ground-truth path length.

use vln::metrics::ground_truth::Task;

/// Words of an instruction: whitespace-separated tokens holding a letter or
/// digit (so a stray "." or "-" is not a word).
pub fn word_count(instruction: &str) -> usize {
    instruction
        .split_whitespace()
        .filter(|w| w.chars().any(char::is_alphanumeric))
        .count()
}

/// The (short, long) limits: R2R < 20, 20-40, > 40 words; REVERIE < 15, 15-30, > 30.
fn limits(task: Task) -> (usize, usize) {
    match task {
        Task::R2r => (20, 40),
        Task::Reverie => (15, 30),
    }
}

/// Bucket index 0 (short), 1 (middle, both limits included) or 2 (long).
pub fn length_bucket(task: Task, words: usize) -> usize {
    let (lo, hi) = limits(task);
    if words < lo {
        0
    } else if words <= hi {
        1
    } else {
        2
    }
}

/// Row labels of the three buckets.
pub fn length_labels(task: Task) -> [String; 3] {
    let (lo, hi) = limits(task);
    [
        format!("< {lo} words"),
        format!("{lo}–{hi} words"),
        format!("> {hi} words"),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_words_not_punctuation() {
        assert_eq!(
            word_count("Walk past the sofa . Stop at the 2nd door - then wait."),
            11
        );
        assert_eq!(word_count("  "), 0);
    }

    #[test]
    fn bucket_edges_follow_the_paper() {
        assert_eq!(
            [19, 20, 40, 41].map(|w| length_bucket(Task::R2r, w)),
            [0, 1, 1, 2]
        );
        assert_eq!(
            [14, 15, 30, 31].map(|w| length_bucket(Task::Reverie, w)),
            [0, 1, 1, 2]
        );
        assert_eq!(length_labels(Task::Reverie)[1], "15–30 words");
    }
}
