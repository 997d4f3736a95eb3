//! The subset of XML that OpenCV's `cv::FileStorage` writes: a prolog, comments, elements with
//! attributes (`type_id="opencv-matrix"` becomes the node's tag) and text. An element with
//! child elements becomes a map, one without a scalar of its trimmed text.

use super::tree::{Node, Value, MAX_DEPTH};
use crate::error::{Error, Result};

struct Reader<'a> {
    text: &'a str,
    at: usize,
    origin: &'a str,
    /// Elements open around the one being read.
    depth: usize,
    /// The line at a position at or before `at` (which only grows), so lines are counted once.
    line_at: std::cell::Cell<(usize, usize)>,
}

/// Parses a document into the name of its root element and the root's node.
pub fn parse(text: &str, origin: &str) -> Result<(String, Node)> {
    let mut r = Reader {
        text: text.trim_start_matches('\u{feff}'),
        at: 0,
        origin,
        depth: 0,
        line_at: std::cell::Cell::new((0, 1)),
    };
    r.skip_misc()?;
    let root = r.element()?;
    r.skip_misc()?;
    if r.at < r.text.len() {
        return Err(r.bad("text after the root element"));
    }
    Ok(root)
}

impl<'a> Reader<'a> {
    fn line(&self) -> usize {
        let (pos, line) = self.line_at.get();
        let line = line + self.text[pos..self.at].matches('\n').count();
        self.line_at.set((self.at, line));
        line
    }

    fn bad(&self, msg: &str) -> Error {
        Error::Invalid(format!("{}:{}: XML: {msg}", self.origin, self.line()))
    }

    fn rest(&self) -> &'a str {
        &self.text[self.at..]
    }

    /// Skips `end`-terminated markup that starts here.
    fn skip_past(&mut self, end: &str) -> Result<()> {
        match self.rest().find(end) {
            Some(k) => {
                self.at += k + end.len();
                Ok(())
            }
            None => Err(self.bad(&format!("'{end}' missing"))),
        }
    }

    /// Whitespace, comments, the `<?xml ...?>` prolog and a doctype.
    fn skip_misc(&mut self) -> Result<()> {
        loop {
            let trimmed = self.rest().trim_start();
            self.at = self.text.len() - trimmed.len();
            if trimmed.starts_with("<?") {
                self.skip_past("?>")?;
            } else if trimmed.starts_with("<!--") {
                self.skip_past("-->")?;
            } else if trimmed.starts_with("<!") {
                self.skip_past(">")?;
            } else {
                return Ok(());
            }
        }
    }

    fn name(&mut self) -> Result<String> {
        let len = self
            .rest()
            .find(|c: char| c.is_whitespace() || c == '>' || c == '/' || c == '=')
            .unwrap_or(self.rest().len());
        if len == 0 {
            return Err(self.bad("expected a name"));
        }
        let name = self.rest()[..len].to_string();
        self.at += len;
        Ok(name)
    }

    /// The element that starts here (at its `<`).
    fn element(&mut self) -> Result<(String, Node)> {
        if !self.rest().starts_with('<') {
            return Err(self.bad("expected an element"));
        }
        let line = self.line();
        if self.depth > MAX_DEPTH {
            return Err(self.bad(&format!("elements nested deeper than {MAX_DEPTH} levels")));
        }
        self.at += 1;
        let name = self.name()?;
        let mut tag = None;
        loop {
            let trimmed = self.rest().trim_start();
            self.at = self.text.len() - trimmed.len();
            if let Some(after) = trimmed.strip_prefix("/>") {
                self.at = self.text.len() - after.len();
                let value = Value::Scalar(String::new());
                return Ok((name, Node { value, line, tag }));
            }
            if trimmed.starts_with('>') {
                self.at += 1;
                break;
            }
            let attr = self.name()?;
            let value = self.rest().strip_prefix('=').and_then(|r| {
                let q = r.chars().next().filter(|c| *c == '"' || *c == '\'')?;
                r[1..]
                    .find(q)
                    .map(|end| (r[1..1 + end].to_string(), end + 3))
            });
            let Some((value, len)) = value else {
                return Err(self.bad(&format!(
                    "attribute '{attr}' of <{name}> needs a quoted value"
                )));
            };
            self.at += len;
            if attr == "type_id" {
                tag = Some(value);
            }
        }
        let mut children: Vec<(String, Node)> = Vec::new();
        let mut text = String::new();
        loop {
            let unclosed = format!("{}:{line}: XML: <{name}> is not closed", self.origin);
            let k = self.rest().find('<').ok_or(Error::Invalid(unclosed))?;
            text.push_str(&self.rest()[..k]);
            self.at += k;
            if self.rest().starts_with("<!--") {
                self.skip_past("-->")?;
            } else if let Some(after) = self.rest().strip_prefix("</") {
                let end = after.find('>').ok_or_else(|| self.bad("'>' missing"))?;
                if after[..end].trim() != name {
                    return Err(self.bad(&format!("</{}> closes <{name}>", after[..end].trim())));
                }
                self.at += 2 + end + 1;
                break;
            } else {
                self.depth += 1;
                let child = self.element();
                self.depth -= 1;
                children.push(child?);
            }
        }
        let (value, line) = match children.is_empty() {
            // A text's line is where it starts, and its tokens keep their line breaks
            // (`Node::numbers` counts them): `<data>` is often followed by a line break.
            true => {
                let lead = text.len() - text.trim_start().len();
                let line = line + text[..lead].matches('\n').count();
                (Value::Scalar(unescape(text.trim())), line)
            }
            false => (Value::Map(children), line),
        };
        Ok((name, Node { value, line, tag }))
    }
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opencv_storage() {
        let text = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<w>640</w>\n<!-- c -->\n<m type_id=\"opencv-matrix\">\n  <rows>1</rows>\n  <data>\n    1. 2.5e+02</data></m>\n<e/>\n</opencv_storage>\n";
        let (name, root) = parse(text, "c.xml").unwrap();
        assert_eq!(
            (name.as_str(), root.get("w").unwrap().scalar()),
            ("opencv_storage", Some("640"))
        );
        let m = root.get("m").unwrap();
        assert_eq!((m.tag.as_deref(), m.line), (Some("opencv-matrix"), 5));
        assert_eq!(
            m.get("data").unwrap().numbers("data", "c.xml").unwrap(),
            [1.0, 250.0]
        );
        // Each number's line: <data> on line 7, its numbers on line 8.
        assert_eq!(m.get("data").unwrap().line, 8);
        let (_, root) = parse("<a>\n<data>\n  1. 2.\n  3. x\n</data>\n</a>", "c.xml").unwrap();
        let e = (root.get("data").unwrap().numbers("data", "c.xml"))
            .unwrap_err()
            .to_string();
        assert_eq!(e, "c.xml:4: data: 'x' is not a finite number");
        let e = parse("<a><b>1</c></a>", "c.xml").unwrap_err().to_string();
        assert_eq!(e, "c.xml:1: XML: </c> closes <b>");
        let e = parse("<a>\n<b>1</b>\n", "c.xml").unwrap_err().to_string();
        assert_eq!(e, "c.xml:1: XML: <a> is not closed");
        let deep = "<a>".repeat(100_000);
        let e = parse(&deep, "c.xml").unwrap_err().to_string();
        assert_eq!(e, "c.xml:1: XML: elements nested deeper than 32 levels");
    }
}
