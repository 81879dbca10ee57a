//! From a key path (e.g. `pair[1].filter.d_min_m`) to the line of the configuration text that
//! holds it, via toml_edit's spans, so that validation errors name a line like parse errors do.

use std::ops::Range;

use toml_edit::{ArrayOfTables, ImDocument, InlineTable, Item, Table, Value};

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    Key(&'static str),
    /// An element of an array (of tables or of values), 0-based.
    Index(usize),
}

/// `pair[1].filter.d_min_m`.
pub fn dotted(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// 1-based line and column (in characters) of a byte offset.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

enum Node<'a> {
    Table(&'a Table),
    Inline(&'a InlineTable),
    Tables(&'a ArrayOfTables),
    Value(&'a Value),
}

fn node_of(item: &Item) -> Option<Node<'_>> {
    match item {
        Item::Table(t) => Some(Node::Table(t)),
        Item::ArrayOfTables(a) => Some(Node::Tables(a)),
        Item::Value(Value::InlineTable(t)) => Some(Node::Inline(t)),
        Item::Value(v) => Some(Node::Value(v)),
        Item::None => None,
    }
}

/// The span of the deepest part of `path` present in `doc`: the value itself when present, else
/// the key or table that should contain it (e.g. a pair's header for a missing key).
pub fn find_span(doc: &ImDocument<String>, path: &[Seg]) -> Option<Range<usize>> {
    let mut node = Node::Table(doc.as_table());
    let mut best: Option<Range<usize>> = None;
    for seg in path {
        let next = match (&node, seg) {
            (Node::Table(t), Seg::Key(k)) => {
                if let Some(key) = t.key(k) {
                    best = key.span().or(best);
                }
                t.get(k).and_then(node_of)
            }
            (Node::Inline(t), Seg::Key(k)) => {
                if let Some(key) = t.key(k) {
                    best = key.span().or(best);
                }
                t.get(k).map(|v| match v {
                    Value::InlineTable(t) => Node::Inline(t),
                    v => Node::Value(v),
                })
            }
            (Node::Tables(a), Seg::Index(i)) => a.get(*i).map(Node::Table),
            (Node::Value(Value::Array(a)), Seg::Index(i)) => a.get(*i).map(|v| match v {
                Value::InlineTable(t) => Node::Inline(t),
                v => Node::Value(v),
            }),
            _ => None,
        };
        let Some(next) = next else { break };
        let span = match &next {
            Node::Table(t) => t.span(),
            Node::Inline(t) => t.span(),
            Node::Tables(a) => a.span(),
            Node::Value(v) => v.span(),
        };
        best = span.or(best);
        node = next;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_of_offsets() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 6), (2, 1));
        assert_eq!(line_col(text, text.find('=').unwrap()), (1, 3));
        // Column counts characters, not bytes.
        assert_eq!(line_col(text, text.rfind('=').unwrap()), (2, 4));
    }

    #[test]
    fn finds_values_in_arrays_of_tables_and_falls_back_to_the_table() {
        let text =
            "[[pair]]\nname = \"a\"\n\n[[pair]]\nname = \"b\"\n[pair.filter]\nd_min_m = 0.5\n";
        let doc = ImDocument::parse(text.to_string()).unwrap();
        let at = |path: &[Seg]| find_span(&doc, path).map(|s| line_col(text, s.start).0);
        use Seg::*;
        assert_eq!(at(&[Key("pair"), Index(1), Key("name")]), Some(5));
        assert_eq!(
            at(&[Key("pair"), Index(1), Key("filter"), Key("d_min_m")]),
            Some(7)
        );
        assert_eq!(at(&[Key("pair"), Index(0), Key("name")]), Some(2));
        // A key that is absent: the line of its table's header.
        assert!(at(&[Key("pair"), Index(1), Key("filter"), Key("d_max_m")]).is_some());
        assert_eq!(
            dotted(&[Key("pair"), Index(1), Key("filter"), Key("d_min_m")]),
            "pair[1].filter.d_min_m"
        );
    }
}
