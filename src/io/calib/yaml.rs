//! The subset of YAML that calibration tools write: block maps and sequences by indentation
//! (PyYAML's sequences at their key's indentation included), flow lists and maps (`[a, b]`,
//! `{k: v}`, also over several lines), plain and quoted scalars, tags (`!!opencv-matrix`),
//! comments, and OpenCV's `%YAML:1.0` header, which YAML libraries refuse. Anchors, aliases,
//! multi-line plain scalars, block scalars (`|`, `>`) and escapes in quoted scalars are not
//! part of it.

use super::tree::{Node, Value, MAX_DEPTH};
use crate::error::{Error, Result};

/// A line with its comment and trailing space removed; `text` starts at `indent`.
struct Line {
    no: usize,
    indent: usize,
    text: String,
}

/// Parses a YAML document into its root node.
pub fn parse(text: &str, origin: &str) -> Result<Node> {
    let mut lines = logical_lines(text.trim_start_matches('\u{feff}'), origin)?;
    let Some(first) = lines.first() else {
        return Err(Error::Invalid(format!("{origin}: empty YAML document")));
    };
    let indent = first.indent;
    let mut i = 0;
    let root = block(&mut lines, &mut i, indent, 0, origin)?;
    match lines.get(i) {
        None => Ok(root),
        Some(l) => Err(bad(
            origin,
            l.no,
            "a line that does not continue the document at its indentation",
        )),
    }
}

fn bad(origin: &str, line: usize, msg: &str) -> Error {
    Error::Invalid(format!("{origin}:{line}: YAML: {msg}"))
}

/// The characters of `text` outside quoted scalars, with their byte offsets. A quote opens a
/// scalar only where one can start (the text's start, after `: `, `- `, `[`, `{` or `,`), so
/// the apostrophe of `Bob's camera` is plain text. A scalar ends at its next quote, as in
/// [`flow`]: escapes are not read (the calibration tools write none).
fn unquoted(text: &str) -> impl Iterator<Item = (usize, char)> + '_ {
    let mut quote = None;
    let (mut can_open, mut prev) = (true, ' ');
    text.char_indices().filter(move |&(_, c)| {
        let outside = match quote {
            Some(q) => {
                if c == q {
                    quote = None;
                }
                false
            }
            None if can_open && (c == '"' || c == '\'') => {
                quote = Some(c);
                false
            }
            None => true,
        };
        can_open = match c {
            '[' | '{' | ',' => outside,
            c if c.is_whitespace() => can_open || matches!(prev, ':' | '-'),
            _ => false,
        };
        prev = c;
        outside
    })
}

/// Text up to a `#` comment that is outside quotes and starts the line or follows a space.
fn strip_comment(line: &str) -> &str {
    let comment = unquoted(line).find(|&(at, c)| {
        c == '#'
            && line[..at]
                .chars()
                .next_back()
                .is_none_or(char::is_whitespace)
    });
    match comment {
        Some((at, _)) => &line[..at],
        None => line,
    }
}

/// Open minus closed brackets outside quotes.
fn bracket_depth(text: &str) -> i64 {
    unquoted(text)
        .map(|(_, c)| match c {
            '[' | '{' => 1,
            ']' | '}' => -1,
            _ => 0,
        })
        .sum()
}

/// The non-blank lines, without comments, directives and document markers; a flow list or
/// map that spans several lines is joined into its first line (with its line breaks).
fn logical_lines(text: &str, origin: &str) -> Result<Vec<Line>> {
    let mut out: Vec<Line> = Vec::new();
    let mut open: Option<(Line, i64)> = None;
    for (i, raw) in text.lines().enumerate() {
        let no = i + 1;
        let code = strip_comment(raw).trim_end();
        if let Some((mut line, depth)) = open.take() {
            // The break is kept, so that each value of the collection knows its line.
            line.text.push('\n');
            line.text.push_str(code.trim());
            let depth = depth + bracket_depth(code);
            match depth > 0 {
                true => open = Some((line, depth)),
                false => out.push(line),
            }
            continue;
        }
        let body = code.trim_start();
        if body.is_empty()
            || (body.len() == code.len() && body.starts_with('%'))
            || body == "---"
            || body == "..."
        {
            continue;
        }
        let lead = &code[..code.len() - body.len()];
        if lead.contains('\t') {
            return Err(bad(
                origin,
                no,
                "a tab in the indentation (YAML indents with spaces)",
            ));
        }
        let line = Line {
            no,
            indent: lead.len(),
            text: body.to_string(),
        };
        match bracket_depth(body) {
            d if d > 0 => open = Some((line, d)),
            _ => out.push(line),
        }
    }
    if let Some((line, _)) = open {
        return Err(bad(origin, line.no, "a '[' or '{' that is never closed"));
    }
    Ok(out)
}

fn is_item(text: &str) -> bool {
    text == "-" || text.starts_with("- ")
}

/// Where `key: value` splits: the first `:` outside quotes and brackets that ends the text or
/// is followed by a space.
fn key_colon(text: &str) -> Option<usize> {
    let mut depth = 0;
    let bytes = text.as_bytes();
    for (at, c) in unquoted(text) {
        match c {
            '[' | '{' => depth += 1,
            ']' | '}' => depth -= 1,
            ':' if depth == 0 && bytes.get(at + 1).is_none_or(|b| *b == b' ') => return Some(at),
            _ => {}
        }
    }
    None
}

/// The block node whose first line is `lines[*i]`, at `indent`.
fn block(
    lines: &mut [Line],
    i: &mut usize,
    indent: usize,
    depth: usize,
    origin: &str,
) -> Result<Node> {
    let start = lines[*i].no;
    if depth > MAX_DEPTH {
        return Err(bad(
            origin,
            start,
            &format!("nested deeper than {MAX_DEPTH} levels"),
        ));
    }
    if is_item(&lines[*i].text) {
        let mut items = Vec::new();
        while *i < lines.len() && lines[*i].indent == indent && is_item(&lines[*i].text) {
            let rest = lines[*i].text[1..].trim_start().to_string();
            if rest.is_empty() {
                let no = lines[*i].no;
                *i += 1;
                items.push(match lines.get(*i) {
                    Some(next) if next.indent > indent => {
                        let deeper = next.indent;
                        block(lines, i, deeper, depth + 1, origin)?
                    }
                    _ => scalar_node(String::new(), no),
                });
            } else {
                // `- x` is read as if x stood on its own line where it starts.
                let at = indent + lines[*i].text.len() - rest.len();
                lines[*i].indent = at;
                lines[*i].text = rest;
                items.push(block(lines, i, at, depth + 1, origin)?);
            }
        }
        return Ok(Node {
            value: Value::Seq(items),
            line: start,
            tag: None,
        });
    }
    let Some(_) = key_colon(&lines[*i].text) else {
        // A scalar or flow collection on its own (a sequence item).
        let node = inline(&lines[*i].text, start, origin)?;
        *i += 1;
        return match lines.get(*i) {
            Some(next) if next.indent > indent => {
                Err(bad(origin, next.no, "unexpected indentation"))
            }
            _ => Ok(node),
        };
    };
    let mut entries: Vec<(String, Node)> = Vec::new();
    // A set, so that a hostile map of many keys is not checked in quadratic time.
    let mut keys = std::collections::HashSet::new();
    while *i < lines.len() && lines[*i].indent == indent {
        let (no, text) = (lines[*i].no, lines[*i].text.clone());
        let Some(colon) = key_colon(&text) else {
            return Err(bad(
                origin,
                no,
                &format!("expected 'key: value', found '{text}'"),
            ));
        };
        let key = unquote(text[..colon].trim());
        if !keys.insert(key.clone()) {
            return Err(bad(origin, no, &format!("key '{key}' appears twice")));
        }
        let mut rest = text[colon + 1..].trim();
        let mut tag = None;
        if rest.starts_with('!') {
            let (t, r) = rest.split_once(' ').unwrap_or((rest, ""));
            tag = Some(t.trim_start_matches('!').to_string());
            rest = r.trim();
        }
        let mut node = if rest.is_empty() {
            *i += 1;
            match lines.get(*i) {
                Some(next)
                    if next.indent > indent || (next.indent == indent && is_item(&next.text)) =>
                {
                    let at = next.indent;
                    block(lines, i, at, depth + 1, origin)?
                }
                _ => scalar_node(String::new(), no),
            }
        } else {
            let node = inline(rest, no, origin)?;
            *i += 1;
            if let Some(next) = lines.get(*i).filter(|n| n.indent > indent) {
                return Err(bad(origin, next.no, "unexpected indentation"));
            }
            node
        };
        node.line = no;
        node.tag = tag.or(node.tag);
        entries.push((key, node));
    }
    Ok(Node {
        value: Value::Map(entries),
        line: start,
        tag: None,
    })
}

fn scalar_node(s: String, line: usize) -> Node {
    Node {
        value: Value::Scalar(s),
        line,
        tag: None,
    }
}

fn unquote(s: &str) -> String {
    let quoted = s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')));
    match quoted {
        true => s[1..s.len() - 1].to_string(),
        false => s.to_string(),
    }
}

/// A value written on one logical line (a flow collection may span several, joined with
/// `\n`): a flow collection or a scalar.
fn inline(text: &str, line: usize, origin: &str) -> Result<Node> {
    if !text.starts_with(['[', '{']) {
        return Ok(scalar_node(unquote(text), line));
    }
    let chars: Vec<char> = text.chars().collect();
    let mut cur = Cursor {
        c: &chars,
        at: 0,
        line,
    };
    let node = flow(&mut cur, 0, origin)?;
    cur.skip_space();
    match cur.peek() {
        None => Ok(node),
        Some(_) => Err(bad(
            origin,
            cur.line,
            &format!(
                "unexpected text after the closing bracket in '{}'",
                text.replace('\n', " ")
            ),
        )),
    }
}

/// A position in a flow collection and its line, counted as the position moves on.
struct Cursor<'a> {
    c: &'a [char],
    at: usize,
    line: usize,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<char> {
        self.c.get(self.at).copied()
    }

    fn bump(&mut self) {
        if self.peek() == Some('\n') {
            self.line += 1;
        }
        self.at += 1;
    }

    fn skip_space(&mut self) {
        while self.peek().is_some_and(char::is_whitespace) {
            self.bump();
        }
    }

    /// The text from `begin` to here, its line breaks folded into spaces as YAML folds them.
    fn taken(&self, begin: usize) -> String {
        let s: String = self.c[begin..self.at].iter().collect();
        s.replace('\n', " ")
    }
}

/// One value inside a flow collection, starting at the cursor; each node has its own line.
fn flow(cur: &mut Cursor, depth: usize, origin: &str) -> Result<Node> {
    if depth > MAX_DEPTH {
        return Err(bad(
            origin,
            cur.line,
            &format!("nested deeper than {MAX_DEPTH} levels"),
        ));
    }
    cur.skip_space();
    let line = cur.line;
    let unclosed = || bad(origin, line, "a flow list or map that is not closed");
    let open = cur.peek();
    match open {
        Some('[') | Some('{') => {
            let close = if open == Some('[') { ']' } else { '}' };
            cur.bump();
            let (mut items, mut entries) = (Vec::new(), Vec::new());
            loop {
                cur.skip_space();
                match cur.peek() {
                    None => return Err(unclosed()),
                    Some(ch) if ch == close => {
                        cur.bump();
                        break;
                    }
                    _ => {}
                }
                let value = flow(cur, depth + 1, origin)?;
                if close == '}' {
                    cur.skip_space();
                    if cur.peek() != Some(':') {
                        return Err(bad(origin, cur.line, "expected 'key: value' in a flow map"));
                    }
                    cur.bump();
                    let key = value.scalar().unwrap_or_default().to_string();
                    entries.push((key, flow(cur, depth + 1, origin)?));
                } else {
                    items.push(value);
                }
                cur.skip_space();
                match cur.peek() {
                    Some(',') => cur.bump(),
                    Some(ch) if ch == close => {}
                    Some(other) => {
                        return Err(bad(
                            origin,
                            cur.line,
                            &format!("expected ',' or '{close}', found '{other}'"),
                        ))
                    }
                    None => return Err(unclosed()),
                }
            }
            let value = match close {
                ']' => Value::Seq(items),
                _ => Value::Map(entries),
            };
            Ok(Node {
                value,
                line,
                tag: None,
            })
        }
        Some(q @ ('"' | '\'')) => {
            cur.bump();
            let begin = cur.at;
            while cur.peek().is_some_and(|ch| ch != q) {
                cur.bump();
            }
            if cur.peek().is_none() {
                return Err(bad(origin, line, "a quoted string that is not closed"));
            }
            let s = cur.taken(begin);
            cur.bump();
            Ok(scalar_node(s, line))
        }
        _ => {
            // A plain scalar ends at a separator, a bracket, or a `:` that starts a value.
            let ends = |cur: &Cursor| match cur.peek() {
                None | Some(',' | ']' | '}') => true,
                Some(':') => cur.c.get(cur.at + 1).is_none_or(|n| n.is_whitespace()),
                _ => false,
            };
            let begin = cur.at;
            while !ends(cur) {
                cur.bump();
            }
            Ok(scalar_node(cur.taken(begin).trim().to_string(), line))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(n: &Node) -> Vec<f64> {
        n.numbers("x", "t").unwrap()
    }

    #[test]
    fn block_and_flow_styles() {
        let text = "%YAML:1.0\n---\ncam0:\n  T_cn_cnm1:\n  - - 1.0\n    - 2.0\n  - [3, 4]\n  intrinsics:\n  - 458.6 # fu\n  - 457.3\n  rostopic: /cam0/image_raw\nm: !!opencv-matrix\n   rows: 1\n   data: [ 1., 2.,\n       3. ]\nq: {a: 1, b: [2]}\ns: \"x # not a comment\"\n";
        let root = parse(text, "t").unwrap();
        let cam = root.get("cam0").unwrap();
        assert_eq!(numbers(cam.get("intrinsics").unwrap()), [458.6, 457.3]);
        let Value::Seq(rows) = &cam.get("T_cn_cnm1").unwrap().value else {
            panic!()
        };
        assert_eq!(
            (numbers(&rows[0]), numbers(&rows[1])),
            (vec![1.0, 2.0], vec![3.0, 4.0])
        );
        assert_eq!(
            cam.get("rostopic").unwrap().scalar(),
            Some("/cam0/image_raw")
        );
        let m = root.get("m").unwrap();
        assert_eq!((m.tag.as_deref(), m.line), (Some("opencv-matrix"), 12));
        assert_eq!(numbers(m.get("data").unwrap()), [1.0, 2.0, 3.0]);
        assert_eq!(m.get("data").unwrap().line, 14);
        assert_eq!(numbers(root.get("q").unwrap().get("b").unwrap()), [2.0]);
        assert_eq!(root.get("s").unwrap().scalar(), Some("x # not a comment"));
    }

    #[test]
    fn apostrophes_in_plain_text_open_no_quote() {
        let text = "comment: [Bob's camera] # it's the left one\nname: 'a: b' # c\nn: [1, 2]\n";
        let root = parse(text, "t").unwrap();
        let comment = root.get("comment").unwrap();
        let Value::Seq(items) = &comment.value else {
            panic!("{comment:?}")
        };
        assert_eq!(items[0].scalar(), Some("Bob's camera"));
        assert_eq!(root.get("name").unwrap().scalar(), Some("a: b"));
        assert_eq!(numbers(root.get("n").unwrap()), [1.0, 2.0]);
    }

    #[test]
    fn values_of_a_list_over_several_lines_keep_their_lines() {
        let root = parse(
            "a: 1\ndata: [ 1., 2.,\n   3., 'x\n   y',\n   {k: 5} ]\n",
            "t",
        )
        .unwrap();
        let Value::Seq(items) = &root.get("data").unwrap().value else {
            panic!()
        };
        let lines: Vec<usize> = items.iter().map(|n| n.line).collect();
        assert_eq!(lines, [2, 2, 3, 3, 5]);
        assert_eq!(items[3].scalar(), Some("x y"));
        assert_eq!(items[4].get("k").unwrap().line, 5);
        // A missing comma joins two numbers into one value, on its own line.
        let root2 = parse("data: [ 1.,\n  2. 3.,\n  4. ]\n", "c.yaml").unwrap();
        let e = (root2.get("data").unwrap().numbers("data", "c.yaml"))
            .unwrap_err()
            .to_string();
        assert_eq!(e, "c.yaml:2: data: '2. 3.' is not a finite number");
        let root3 = parse("data: [ 1.,\n  'x\n  y' ]\n", "t").unwrap();
        let e = (root3.get("data").unwrap().numbers("data", "t"))
            .unwrap_err()
            .to_string();
        assert_eq!(e, "t:2: data: 'x y' is not a finite number");
    }

    #[test]
    fn syntax_errors_name_the_line() {
        let e = |t: &str| parse(t, "c.yaml").unwrap_err().to_string();
        assert_eq!(
            e("a: [1, 2\nb: 3\n"),
            "c.yaml:1: YAML: a '[' or '{' that is never closed"
        );
        assert_eq!(
            e("a: 1\n  b: 2\n"),
            "c.yaml:2: YAML: unexpected indentation"
        );
        assert_eq!(e("a: 1\na: 2\n"), "c.yaml:2: YAML: key 'a' appears twice");
        assert_eq!(
            e("a:\n\t- 1\n"),
            "c.yaml:2: YAML: a tab in the indentation (YAML indents with spaces)"
        );
    }
}
