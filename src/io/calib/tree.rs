//! The tree that the YAML and XML readers of calibration files build: maps, sequences and
//! scalars, each with the line it starts on, so that errors can point at it.

use crate::error::{Error, Result};

/// Deepest nesting the readers accept: calibration files nest three or four levels, and a
/// limit keeps hostile input from exhausting the stack.
pub const MAX_DEPTH: usize = 32;

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Scalar(String),
    Seq(Vec<Node>),
    /// Keys in file order.
    Map(Vec<(String, Node)>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub value: Value,
    /// 1-based line where the node starts.
    pub line: usize,
    /// A YAML tag without its `!`s (`opencv-matrix`), or XML's `type_id` attribute.
    pub tag: Option<String>,
}

impl Node {
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k == key).map(|(_, n)| n),
            _ => None,
        }
    }

    pub fn scalar(&self) -> Option<&str> {
        match &self.value {
            Value::Scalar(s) => Some(s),
            _ => None,
        }
    }

    /// The numbers of a sequence of scalars, or of one scalar holding numbers separated by
    /// whitespace (OpenCV's XML `<data>`, whose line breaks count for the line of each);
    /// `what` names the field in errors.
    pub fn numbers(&self, what: &str, origin: &str) -> Result<Vec<f64>> {
        let at = |msg: String| Error::Invalid(format!("{origin}:{}: {what}: {msg}", self.line));
        let texts: Vec<(usize, &str)> = match &self.value {
            Value::Scalar(s) => (s.split('\n').enumerate())
                .flat_map(|(k, l)| l.split_whitespace().map(move |t| (self.line + k, t)))
                .collect(),
            Value::Seq(items) => items
                .iter()
                .map(|n| {
                    n.scalar().map(|s| (n.line, s)).ok_or_else(|| {
                        at("expected a list of numbers, found a nested list or map".into())
                    })
                })
                .collect::<Result<_>>()?,
            Value::Map(_) => return Err(at("expected numbers, found a map".into())),
        };
        texts
            .into_iter()
            .map(|(line, t)| {
                t.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        Error::Invalid(format!(
                            "{origin}:{line}: {what}: '{t}' is not a finite number"
                        ))
                    })
            })
            .collect()
    }
}
