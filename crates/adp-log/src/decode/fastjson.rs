//! A fast path for the two JSON messages replay reads most: action chunks and poses.
//!
//! A small scanner reads the bytes in place (keys compared as bytes, numbers parsed by the
//! standard library, which rounds correctly, as `serde_json` does with `float_roundtrip`).
//! Whenever it meets anything it does not handle exactly as the `serde` path would (an
//! escape in a key, a duplicate field, a number out of range, malformed JSON), it gives up
//! and the caller decodes the message with `serde_json`, so both paths accept the same
//! messages and produce the same values.

use crate::event::{Action, ChunkConventions};

const MAX_DEPTH: usize = 64;

struct Scan<'a> {
    /// The message, checked to be UTF-8 once, so that numbers and strings need no check.
    s: &'a str,
    b: &'a [u8],
    i: usize,
}

impl<'a> Scan<'a> {
    fn new(data: &'a [u8]) -> Option<Self> {
        let s = std::str::from_utf8(data).ok()?;
        Some(Scan {
            s,
            b: s.as_bytes(),
            i: 0,
        })
    }

    #[inline(always)]
    fn ws(&mut self) {
        while let Some(&c) = self.b.get(self.i) {
            if matches!(c, b' ' | b'\n' | b'\r' | b'\t') {
                self.i += 1;
            } else {
                break;
            }
        }
    }

    #[inline(always)]
    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.b.get(self.i).copied()
    }

    #[inline(always)]
    fn byte(&mut self, c: u8) -> Option<()> {
        if self.peek()? == c {
            self.i += 1;
            Some(())
        } else {
            None
        }
    }

    fn literal(&mut self, word: &[u8]) -> bool {
        self.ws();
        if self.b.get(self.i..self.i + word.len()) == Some(word) {
            self.i += word.len();
            true
        } else {
            false
        }
    }

    /// A string without escapes, returned raw (the quotes excluded).
    #[inline(always)]
    fn plain_str(&mut self) -> Option<&'a [u8]> {
        self.byte(b'"')?;
        let rest = self.b.get(self.i..)?;
        let end = rest
            .iter()
            .position(|&c| c == b'"' || c == b'\\' || c < 0x20)?;
        if rest[end] != b'"' {
            return None;
        }
        self.i += end + 1;
        Some(&rest[..end])
    }

    /// Any string, escapes included (validated, not decoded).
    fn skip_str(&mut self) -> Option<()> {
        self.byte(b'"')?;
        loop {
            let c = *self.b.get(self.i)?;
            self.i += 1;
            match c {
                b'"' => break,
                b'\\' => {
                    let e = *self.b.get(self.i)?;
                    self.i += 1;
                    match e {
                        b'"' | b'\\' | b'/' | b'b' | b'f' | b'n' | b'r' | b't' => {}
                        b'u' => {
                            let hex = self.b.get(self.i..self.i + 4)?;
                            if !hex.iter().all(u8::is_ascii_hexdigit) {
                                return None;
                            }
                            self.i += 4;
                        }
                        _ => return None,
                    }
                }
                c if c < 0x20 => return None,
                _ => {}
            }
        }
        Some(())
    }

    /// The extent of a JSON number at the cursor, checked against the grammar
    /// `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`.
    #[inline(always)]
    fn number_text(&mut self) -> Option<(&'a str, bool)> {
        self.ws();
        let b = self.b;
        let start = self.i;
        let mut i = start;
        let digit = |i: usize| b.get(i).is_some_and(u8::is_ascii_digit);
        if b.get(i) == Some(&b'-') {
            i += 1;
        }
        match b.get(i) {
            Some(b'0') => i += 1,
            Some(b'1'..=b'9') => {
                while digit(i) {
                    i += 1;
                }
            }
            _ => return None,
        }
        let mut integral = true;
        if b.get(i) == Some(&b'.') {
            integral = false;
            i += 1;
            if !digit(i) {
                return None;
            }
            while digit(i) {
                i += 1;
            }
        }
        if matches!(b.get(i), Some(b'e' | b'E')) {
            integral = false;
            i += 1;
            if matches!(b.get(i), Some(b'+' | b'-')) {
                i += 1;
            }
            if !digit(i) {
                return None;
            }
            while digit(i) {
                i += 1;
            }
        }
        self.i = i;
        Some((self.s.get(start..i)?, integral))
    }

    /// A number, or `null` read as NaN.
    #[inline(always)]
    fn f64_or_null(&mut self) -> Option<f64> {
        if self.peek()? == b'n' {
            return self.literal(b"null").then_some(f64::NAN);
        }
        let (text, _) = self.number_text()?;
        let v: f64 = text.parse().ok()?;
        // serde_json refuses numbers beyond the f64 range; leave those to it.
        v.is_finite().then_some(v)
    }

    /// An unsigned integer, or `null` for `None`.
    fn u64_or_null(&mut self) -> Option<Option<u64>> {
        if self.peek()? == b'n' {
            return self.literal(b"null").then_some(None);
        }
        let (text, integral) = self.number_text()?;
        if !integral || text.starts_with('-') {
            return None;
        }
        text.parse().ok().map(Some)
    }

    fn object(&mut self, mut f: impl FnMut(&mut Self, &'a [u8]) -> Option<()>) -> Option<()> {
        self.byte(b'{')?;
        if self.peek()? == b'}' {
            self.i += 1;
            return Some(());
        }
        loop {
            let key = self.plain_str()?;
            self.byte(b':')?;
            f(self, key)?;
            match self.peek()? {
                b',' => self.i += 1,
                b'}' => {
                    self.i += 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    fn array(&mut self, mut f: impl FnMut(&mut Self) -> Option<()>) -> Option<()> {
        self.byte(b'[')?;
        if self.peek()? == b']' {
            self.i += 1;
            return Some(());
        }
        loop {
            f(self)?;
            match self.peek()? {
                b',' => self.i += 1,
                b']' => {
                    self.i += 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    fn skip(&mut self, depth: usize) -> Option<()> {
        if depth > MAX_DEPTH {
            return None;
        }
        match self.peek()? {
            b'{' => {
                self.byte(b'{')?;
                if self.peek()? == b'}' {
                    self.i += 1;
                    return Some(());
                }
                loop {
                    self.skip_str()?;
                    self.byte(b':')?;
                    self.skip(depth + 1)?;
                    match self.peek()? {
                        b',' => self.i += 1,
                        b'}' => {
                            self.i += 1;
                            return Some(());
                        }
                        _ => return None,
                    }
                }
            }
            b'[' => self.array(|s| s.skip(depth + 1)),
            b'"' => self.skip_str(),
            b't' => self.literal(b"true").then_some(()),
            b'f' => self.literal(b"false").then_some(()),
            b'n' => self.literal(b"null").then_some(()),
            _ => self.number_text().map(|_| ()),
        }
    }

    fn end(&mut self) -> Option<()> {
        self.ws();
        (self.i == self.b.len()).then_some(())
    }
}

/// A field the message type does not name: its value is skipped.
fn unknown(s: &mut Scan<'_>, _key: &[u8]) -> Option<()> {
    s.skip(1)
}

/// Marks a field as seen; `None` (give up) when it was seen before, as `serde` refuses
/// duplicate fields.
#[inline(always)]
fn once(seen: &mut u32, bit: u32) -> Option<()> {
    if *seen & bit != 0 {
        return None;
    }
    *seen |= bit;
    Some(())
}

fn text_or_null(s: &mut Scan<'_>, slot: &mut Option<String>) -> Option<()> {
    if s.peek()? == b'n' {
        return s.literal(b"null").then_some(());
    }
    let raw = s.plain_str()?;
    let text = String::from_utf8_lossy(raw);
    if slot.is_none() {
        *slot = Some(text.into_owned());
    }
    Some(())
}

/// An `adp.ActionChunk` message: `(index, omega, actions)`. Captures the frame and
/// rotation names into `conventions` unless `conventions_done`.
pub(crate) fn chunk(
    data: &[u8],
    conventions: &mut ChunkConventions,
    conventions_done: bool,
) -> Option<(Option<u64>, Option<u64>, Vec<Action>)> {
    let mut s = Scan::new(data)?;
    let (mut index, mut omega, mut actions) = (None, None, None);
    let (mut frame, mut rotation) = (None, None);
    let mut seen = 0u32;
    s.object(|s, key| match key {
        b"index" => {
            once(&mut seen, 1)?;
            index = s.u64_or_null()?;
            Some(())
        }
        b"omega" => {
            once(&mut seen, 2)?;
            omega = s.u64_or_null()?;
            Some(())
        }
        b"actions" => {
            once(&mut seen, 4)?;
            let mut rows: Vec<Action> = Vec::with_capacity(8);
            s.array(|s| {
                let mut a = [0.0; 7];
                let mut n = 0;
                s.array(|s| {
                    let slot = a.get_mut(n)?;
                    *slot = s.f64_or_null()?;
                    n += 1;
                    Some(())
                })?;
                (n == 7).then(|| rows.push(a))
            })?;
            actions = Some(rows);
            Some(())
        }
        b"frame" if !conventions_done => {
            once(&mut seen, 8)?;
            text_or_null(s, &mut frame)
        }
        b"rotation" if !conventions_done => {
            once(&mut seen, 16)?;
            text_or_null(s, &mut rotation)
        }
        other => unknown(s, other),
    })?;
    s.end()?;
    let actions = actions?;
    if !conventions_done {
        if conventions.frame.is_none() {
            conventions.frame = frame;
        }
        if conventions.rotation.is_none() {
            conventions.rotation = rotation;
        }
    }
    Some((index, omega, actions))
}

fn xyz(s: &mut Scan<'_>, keys: &[&[u8]]) -> Option<Option<[f64; 4]>> {
    if s.peek()? == b'n' {
        return s.literal(b"null").then_some(None);
    }
    let mut v = [f64::NAN; 4];
    let mut seen = 0u32;
    s.object(|s, key| match keys.iter().position(|k| *k == key) {
        Some(i) => {
            once(&mut seen, 1 << i)?;
            v[i] = s.f64_or_null()?;
            Some(())
        }
        None => unknown(s, key),
    })?;
    Some(Some(v))
}

type Pose = (Option<u64>, [f64; 3], Option<[f64; 4]>);

/// An `adp.EndEffectorPose`, `foxglove.PoseInFrame` or `foxglove.Pose` message:
/// `(step, position, orientation)`.
pub(crate) fn pose(data: &[u8]) -> Option<Pose> {
    const P: &[&[u8]] = &[b"x", b"y", b"z"];
    const Q: &[&[u8]] = &[b"x", b"y", b"z", b"w"];
    let mut s = Scan::new(data)?;
    let mut step = None;
    // The position and orientation of the `pose` body, and the top-level ones.
    let mut body: Option<([f64; 4], Option<[f64; 4]>)> = None;
    let (mut top_p, mut top_q) = (None, None);
    let mut seen = 0u32;
    s.object(|s, key| match key {
        b"step" => {
            once(&mut seen, 1)?;
            step = s.u64_or_null()?;
            Some(())
        }
        b"pose" => {
            once(&mut seen, 2)?;
            if s.peek()? == b'n' {
                return s.literal(b"null").then_some(());
            }
            let (mut p, mut q) = (None, None);
            let mut seen = 0u32;
            s.object(|s, key| match key {
                b"position" => {
                    once(&mut seen, 1)?;
                    // `position` is required inside `pose`: null is an error there.
                    p = Some(xyz(s, P)??);
                    Some(())
                }
                b"orientation" => {
                    once(&mut seen, 2)?;
                    q = xyz(s, Q)?;
                    Some(())
                }
                other => unknown(s, other),
            })?;
            body = Some((p?, q));
            Some(())
        }
        b"position" => {
            once(&mut seen, 4)?;
            top_p = xyz(s, P)?;
            Some(())
        }
        b"orientation" => {
            once(&mut seen, 8)?;
            top_q = xyz(s, Q)?;
            Some(())
        }
        other => unknown(s, other),
    })?;
    s.end()?;
    let (p, q) = match body {
        Some((p, q)) => (p, q.or(top_q)),
        None => (top_p?, top_q),
    };
    Some((step, [p[0], p[1], p[2]], q))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_follow_the_json_grammar() {
        for ok in ["0", "-0", "1.5", "-12e3", "1E+2", "0.000123", "5e-324"] {
            let mut s = Scan::new(ok.as_bytes()).unwrap();
            let v = s.f64_or_null().unwrap();
            assert_eq!(v, ok.parse::<f64>().unwrap(), "{ok}");
        }
        for bad in ["+1", ".5", "1.", "01", "1e", "-", "1e400", "NaN", "inf"] {
            let mut s = Scan::new(bad.as_bytes()).unwrap();
            let r = s.f64_or_null();
            assert!(r.is_none() || s.i < bad.len(), "{bad}");
        }
    }

    #[test]
    fn gives_up_where_serde_would_decide() {
        let mut c = ChunkConventions::default();
        assert!(chunk(br#"{"actions":[[1,2,3,4,5,6,7]]}"#, &mut c, false).is_some());
        assert!(chunk(br#"{"actions":[[1,2,3,4,5,6]]}"#, &mut c, false).is_none());
        assert!(chunk(br#"{"actions":[],"actions":[]}"#, &mut c, false).is_none());
        assert!(chunk(br#"{"index":1.0,"actions":[]}"#, &mut c, false).is_none());
        assert!(chunk(br#"{"a\u0062":1,"actions":[]}"#, &mut c, false).is_none());
        assert!(chunk(br#"{"actions":[]} x"#, &mut c, false).is_none());
        assert!(chunk(br#"{"frame":"bo\"dy","actions":[]}"#, &mut c, false).is_none());
        assert!(
            chunk(
                br#"{"frame":"body","rotation":null,"actions":[]}"#,
                &mut c,
                false
            )
            .is_some()
        );
        assert_eq!(c.frame.as_deref(), Some("body"));
        assert!(pose(br#"{"pose":{"orientation":{}}}"#).is_none());
        assert!(pose(br#"{"pose":{"position":null}}"#).is_none());
        let (step, p, q) =
            pose(br#"{"step":3,"pose":{"position":{"x":1,"y":null}},"orientation":{"w":1}}"#)
                .unwrap();
        assert_eq!(step, Some(3));
        assert_eq!(p[0], 1.0);
        assert!(p[1].is_nan() && p[2].is_nan());
        assert_eq!(q.unwrap()[3], 1.0);
    }
}
