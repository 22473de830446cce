//! Field paths into a message: `pose.position`, `data`, `layout.dim[*].size`,
//! `transforms[0].transform.translation`.
//!
//! A path is a dotted list of field names; a name may carry one index: `[k]` picks element
//! `k` of an array, `[*]` takes every element. Going through an array without an index means
//! `[*]`. The empty path is the message itself.

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};

/// Which elements of an array a path segment takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Index {
    /// `[k]`: element `k`.
    At(usize),
    /// `[*]`: every element.
    All,
}

/// One segment of a [`FieldPath`].
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Segment {
    /// The field's name.
    pub name: String,
    /// An index into the field, when it is an array.
    pub index: Option<Index>,
}

/// A parsed field path (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct FieldPath {
    /// The segments; empty for the message itself.
    pub segments: Vec<Segment>,
}

impl FieldPath {
    /// The path of the message itself.
    pub fn root() -> Self {
        FieldPath::default()
    }

    /// Parses `a.b[2].c`.
    ///
    /// ```
    /// use adp_log::path::{FieldPath, Index};
    /// let p = FieldPath::parse("layout.dim[*].size")?;
    /// assert_eq!(p.segments.len(), 3);
    /// assert_eq!(p.segments[1].index, Some(Index::All));
    /// assert_eq!(p.to_string(), "layout.dim[*].size");
    /// # Ok::<(), adp_log::Error>(())
    /// ```
    pub fn parse(text: &str) -> Result<FieldPath> {
        let text = text.trim();
        if text.is_empty() {
            return Ok(FieldPath::root());
        }
        let bad = |message: &str| Error::FieldPath {
            path: text.into(),
            message: message.into(),
        };
        let mut segments = Vec::new();
        for part in text.split('.') {
            let (name, index) = match part.find('[') {
                None => (part, None),
                Some(i) => {
                    let inner = part[i..]
                        .strip_prefix('[')
                        .and_then(|s| s.strip_suffix(']'))
                        .ok_or_else(|| bad("an index looks like [3] or [*]"))?;
                    let index = if inner.trim() == "*" {
                        Index::All
                    } else {
                        Index::At(
                            inner
                                .trim()
                                .parse()
                                .map_err(|_| bad("an index looks like [3] or [*]"))?,
                        )
                    };
                    (&part[..i], Some(index))
                }
            };
            let name = name.trim();
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_alphanumeric() || c == '_' || c == '-' || c == '@')
            {
                return Err(bad("every segment needs a field name"));
            }
            segments.push(Segment {
                name: name.into(),
                index,
            });
        }
        Ok(FieldPath { segments })
    }

    /// This path followed by the path `rest`.
    pub fn join(&self, rest: &str) -> Result<FieldPath> {
        let mut out = self.clone();
        out.segments.extend(FieldPath::parse(rest)?.segments);
        Ok(out)
    }

    /// Whether this is the empty path.
    pub fn is_root(&self) -> bool {
        self.segments.is_empty()
    }
}

impl FromStr for FieldPath {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        FieldPath::parse(s)
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.segments.iter().enumerate() {
            if i > 0 {
                f.write_str(".")?;
            }
            f.write_str(&s.name)?;
            match s.index {
                None => {}
                Some(Index::All) => f.write_str("[*]")?,
                Some(Index::At(k)) => write!(f, "[{k}]")?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_display() {
        for p in ["pose.position", "data", "a[0].b[*].c", ""] {
            assert_eq!(FieldPath::parse(p).unwrap().to_string(), p);
        }
        assert!(FieldPath::parse("a..b").is_err());
        assert!(FieldPath::parse("a[x]").is_err());
        assert!(FieldPath::parse("a[1").is_err());
        assert!(FieldPath::root().is_root());
        let j = FieldPath::parse("pose")
            .unwrap()
            .join("position.x")
            .unwrap();
        assert_eq!(j.to_string(), "pose.position.x");
    }
}
