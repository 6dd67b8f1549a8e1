//! The learner's fragment ledger (`summary.json`'s `ledger` and `ledger_total`) as a table
//! for people: one row per actor incarnation, then the total, then whether it balances.

use std::fmt::Write;

/// The ledger's columns in the order printed: what became of the fragments, then `produced`.
pub const COLUMNS: [&str; 7] = [
    "trained",
    "stale",
    "rejected",
    "unused",
    "after_end",
    "lost",
    "produced",
];

/// Why a summary's ledger cannot be shown.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the learner's summary has no readable ledger: {0}")]
pub struct LedgerTableError(String);

fn count(row: &serde_json::Value, key: &str) -> Result<u64, LedgerTableError> {
    row[key]
        .as_u64()
        .ok_or_else(|| LedgerTableError(format!("a row lacks {key}: {row}")))
}

/// The ledger of `summary` (the learner's `summary.json`) as text: a header line
/// `ledger: actor pid trained stale rejected unused after_end lost produced`, a `ledger:` line
/// per row and one for the total, and a last line saying whether every row balances
/// (`produced` = the sum of the other columns) and how many fragments were lost.
pub fn ledger_table(summary: &serde_json::Value) -> Result<String, LedgerTableError> {
    let rows = summary["ledger"]
        .as_array()
        .ok_or_else(|| LedgerTableError("no \"ledger\" array".to_owned()))?;
    let total = &summary["ledger_total"];
    if !total.is_object() {
        return Err(LedgerTableError("no \"ledger_total\"".to_owned()));
    }
    let mut out = String::new();
    let line = |out: &mut String, actor: &str, pid: &str, cells: &[String]| {
        let _ = write!(out, "ledger: {actor:>6} {pid:>8}");
        for c in cells {
            let _ = write!(out, " {c:>9}");
        }
        out.push('\n');
    };
    let header: Vec<String> = COLUMNS.iter().map(|c| (*c).to_owned()).collect();
    line(&mut out, "actor", "pid", &header);
    let mut balanced = true;
    for (r, is_total) in rows.iter().map(|r| (r, false)).chain([(total, true)]) {
        let cells: Vec<u64> = COLUMNS
            .iter()
            .map(|k| count(r, k))
            .collect::<Result<_, _>>()?;
        let (counted, produced) = (cells[..6].iter().sum::<u64>(), cells[6]);
        balanced &= counted == produced;
        let (actor, pid) = if is_total {
            ("total".to_owned(), "-".to_owned())
        } else {
            (
                count(r, "actor_id")?.to_string(),
                count(r, "pid")?.to_string(),
            )
        };
        let cells: Vec<String> = cells.iter().map(u64::to_string).collect();
        line(&mut out, &actor, &pid, &cells);
    }
    let lost = count(total, "lost")?;
    let _ = writeln!(
        out,
        "ledger: {} ({} row(s)); lost {lost}",
        if balanced {
            "balanced: produced = trained + stale + rejected + unused + after_end + lost in every row"
        } else {
            "NOT BALANCED"
        },
        rows.len()
    );
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_and_total_are_shown_and_balance_is_judged() {
        let s = serde_json::json!({
            "ledger": [
                {"actor_id": 0, "pid": 10, "produced": 7, "trained": 6, "stale": 0,
                 "rejected": 0, "unused": 0, "after_end": 1, "lost": 0},
                {"actor_id": 1, "pid": 11, "produced": 6, "trained": 6, "stale": 0,
                 "rejected": 0, "unused": 0, "after_end": 0, "lost": 0}
            ],
            "ledger_total": {"actor_id": 4294967295u64, "pid": 0, "produced": 13, "trained": 12,
                "stale": 0, "rejected": 0, "unused": 0, "after_end": 1, "lost": 0}
        });
        let t = ledger_table(&s).expect("a ledger");
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 5, "{t}");
        assert!(lines[0].split_whitespace().eq([
            "ledger:",
            "actor",
            "pid",
            "trained",
            "stale",
            "rejected",
            "unused",
            "after_end",
            "lost",
            "produced"
        ]));
        assert!(
            lines[3]
                .split_whitespace()
                .eq(["ledger:", "total", "-", "12", "0", "0", "0", "1", "0", "13"])
        );
        assert!(
            lines[4].contains("balanced") && lines[4].ends_with("lost 0"),
            "{t}"
        );
        let mut bad = s.clone();
        bad["ledger"][1]["produced"] = 9.into();
        assert!(
            ledger_table(&bad)
                .expect("a ledger")
                .contains("NOT BALANCED")
        );
        assert!(ledger_table(&serde_json::json!({})).is_err());
    }
}
