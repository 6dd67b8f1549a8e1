//! The README's bench block: the part between `<!-- bench:begin -->` and `<!-- bench:end -->`.

use super::BenchError;

/// The marker that opens the README's bench block.
pub const BEGIN: &str = "<!-- bench:begin -->";
/// The marker that closes it.
pub const END: &str = "<!-- bench:end -->";

/// `text` with the part between the markers replaced by `block`.
pub fn splice(text: &str, block: &str) -> Result<String, BenchError> {
    let (Some(a), Some(b)) = (text.find(BEGIN), text.find(END)) else {
        return Err(BenchError::NoMarkers);
    };
    if a >= b {
        return Err(BenchError::MarkersOutOfOrder);
    }
    Ok(format!("{}{BEGIN}\n{block}\n{}", &text[..a], &text[b..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splice_replaces_only_the_block() {
        let text = format!("intro\n{BEGIN}\nold\n{END}\ntail\n");
        assert_eq!(
            splice(&text, "new").unwrap(),
            format!("intro\n{BEGIN}\nnew\n{END}\ntail\n")
        );
    }

    #[test]
    fn splice_needs_both_markers_in_order() {
        assert!(matches!(
            splice("no markers", "x"),
            Err(BenchError::NoMarkers)
        ));
        let text = format!("{END}\n{BEGIN}\n");
        assert!(matches!(
            splice(&text, "x"),
            Err(BenchError::MarkersOutOfOrder)
        ));
    }
}
