//! Where in a scenario's text a key is: line and column of a byte offset, and the span of a
//! key path's value.

use std::ops::Range;

/// Line and column (1-based, column in characters) of byte `offset` in `text`.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The span of the value at `path` (`a.b[2].c`) in the TOML `text`, or of the deepest prefix found.
pub(super) fn locate(text: &str, path: &str) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let root_span = root.span();
    let value = toml::de::DeValue::Table(root.into_inner());
    let mut cur = &value;
    let mut span = root_span;
    for seg in path.split('.') {
        let (name, index) = match seg.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (seg, None),
        };
        let Some(next) = cur.get(name) else {
            return Some(span);
        };
        span = next.span();
        cur = next.get_ref();
        if let Some(i) = index {
            let Some(next) = cur.get(i) else {
                return Some(span);
            };
            span = next.span();
            cur = next.get_ref();
        }
    }
    Some(span)
}
