//! CDR (the ROS 2 wire format) decoded through a compiled plan.
//!
//! [`CdrPlan::compile`] turns a [`MessageDefinition`] and the field paths a reader wants
//! into a flat list of operations: runs of fixed-size fields become one aligned block with
//! precomputed offsets, strings and unwanted sequences are skipped by their length prefix,
//! and everything after the last wanted field is dropped. [`CdrPlan::decode`] then walks a
//! message once, writing each wanted number (as `f64`) into reusable output buffers: no
//! allocation per message once the buffers have grown.
//!
//! Wire rules (OMG CDR as ROS 2 uses it, "XCDR1"): a 4-byte encapsulation header
//! (`00 01` little endian, `00 00` big endian, then two option bytes); each primitive is
//! aligned to its size relative to the end of that header; strings and sequences carry a
//! 4-byte-aligned `uint32` length (strings count their NUL terminator); fixed arrays carry
//! none; struct members follow each other with no padding of their own; an empty sequence
//! aligns nothing after its length. Other encapsulations (parameter lists, XCDR2) are
//! reported as unsupported.

use crate::error::{DecodeError, Error, Result};
use crate::path::{FieldPath, Index};
use crate::ros2msg::{ArrayKind, BaseType, FieldDef, MessageDefinition, MessageType, Primitive};

/// Deepest nesting of message types a plan follows (guards against recursive definitions).
const MAX_DEPTH: usize = 32;

/// The most fields (counted once per place they appear) a plan may compile.
const MAX_FIELDS: usize = 1 << 16;

/// Fixed primitive arrays up to this length become block reads; longer ones a loop.
const MAX_FIXED_LEAVES: usize = 64;

/// Decoded numbers, one buffer per requested path; reused from message to message.
#[derive(Debug, Clone, Default)]
pub struct CdrValues {
    vals: Vec<Vec<f64>>,
}

impl CdrValues {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The values of request `i` from the last decode, in wire order.
    pub fn get(&self, i: usize) -> &[f64] {
        self.vals.get(i).map_or(&[], Vec::as_slice)
    }

    fn reset(&mut self, n: usize) {
        if self.vals.len() < n {
            self.vals.resize_with(n, Vec::new);
        }
        for v in &mut self.vals {
            v.clear();
        }
    }
}

/// A compiled decode plan for one message type and a set of requested field paths.
#[derive(Debug, Clone)]
pub struct CdrPlan {
    ops: Vec<Op>,
    outputs: usize,
}

#[derive(Debug, Clone, Copy)]
struct Leaf {
    offset: usize,
    prim: Primitive,
    out: u16,
}

#[derive(Debug, Clone, Copy)]
enum Count {
    Fixed(usize),
    Prefixed,
}

#[derive(Debug, Clone)]
enum Op {
    /// Align to `align`, then `size` bytes with fixed offsets.
    Fixed {
        align: usize,
        size: usize,
        reads: Vec<Leaf>,
    },
    /// A string: aligned `uint32` length, then that many bytes.
    Str,
    /// An array of primitives; each target takes every element (`None`) or one.
    PrimSeq {
        prim: Primitive,
        count: Count,
        targets: Vec<(Option<usize>, u16)>,
    },
    /// An array of strings.
    StrSeq { count: Count },
    /// An array of messages: `body` for each element, except the elements listed in
    /// `picks`, which have their own.
    StructSeq {
        count: Count,
        body: Vec<Op>,
        picks: Vec<(usize, Vec<Op>)>,
    },
    /// A field this decoder cannot walk (e.g. `wstring`); an error if reached.
    Unsupported(String),
}

impl Op {
    fn has_reads(&self) -> bool {
        match self {
            Op::Fixed { reads, .. } => !reads.is_empty(),
            Op::PrimSeq { targets, .. } => !targets.is_empty(),
            Op::StructSeq { body, picks, .. } => {
                body.iter().any(Op::has_reads)
                    || picks.iter().any(|(_, b)| b.iter().any(Op::has_reads))
            }
            Op::Str | Op::StrSeq { .. } | Op::Unsupported(_) => false,
        }
    }

    fn unsupported(&self) -> Option<&str> {
        match self {
            Op::Unsupported(m) => Some(m),
            Op::StructSeq { body, picks, .. } => body
                .iter()
                .chain(picks.iter().flat_map(|(_, b)| b.iter()))
                .find_map(Op::unsupported),
            _ => None,
        }
    }
}

/// The requested paths as a tree.
#[derive(Debug, Default, Clone)]
struct Want {
    all: Option<u16>,
    children: Vec<(String, Option<Index>, Want)>,
}

/// What is wanted of a message.
#[derive(Clone, Copy)]
enum WantRef<'a> {
    Nothing,
    /// Every number below, into this output, asked for by a path ending here.
    All(u16),
    /// Every number below, because an enclosing message was asked for whole: text below
    /// is skipped rather than refused.
    Inherited(u16),
    Node(&'a Want),
}

impl<'a> WantRef<'a> {
    fn of(node: &'a Want) -> Self {
        match node.all {
            Some(o) => WantRef::All(o),
            None => WantRef::Node(node),
        }
    }
}

/// Merges the wants several paths have of one field.
fn merge(path: &str, wants: &[&Want]) -> Result<Option<Want>> {
    match wants {
        [] => Ok(None),
        [one] => Ok(Some((*one).clone())),
        many => {
            let mut out = Want::default();
            for w in many {
                if w.all.is_some() {
                    if out.all.is_some() {
                        return Err(path_error(path, "overlaps another requested path"));
                    }
                    out.all = w.all;
                }
                out.children.extend(w.children.iter().cloned());
            }
            if out.all.is_some() && !out.children.is_empty() {
                return Err(path_error(path, "overlaps another requested path"));
            }
            Ok(Some(out))
        }
    }
}

/// What paths want of one field.
struct FieldWant<'a> {
    /// Every number below goes here (the enclosing message was asked for whole).
    inherited: Option<u16>,
    /// Wants without an index or with `[*]`.
    every: Vec<&'a Want>,
    /// Wants of single elements.
    picks: Vec<(usize, &'a Want)>,
    /// Whether any path gave this field an index.
    indexed: bool,
}

impl FieldWant<'_> {
    fn nothing() -> Self {
        FieldWant {
            inherited: None,
            every: Vec::new(),
            picks: Vec::new(),
            indexed: false,
        }
    }

    fn explicit(&self) -> bool {
        !self.every.is_empty() || !self.picks.is_empty()
    }
}

struct Builder<'d> {
    def: &'d MessageDefinition,
    /// Fields left to compile: a definition whose nested types multiply out to more
    /// is refused rather than compiled for ever.
    budget: &'d std::cell::Cell<usize>,
    ops: Vec<Op>,
    block: Option<(usize, usize, Vec<Leaf>)>,
}

fn path_error(path: &str, message: impl Into<String>) -> Error {
    Error::FieldPath {
        path: path.into(),
        message: message.into(),
    }
}

/// The output a leaf want names, or an error when the path goes on below a number.
fn leaf(w: &Want, path: &str) -> Result<u16> {
    match (w.all, w.children.first()) {
        (Some(o), None) => Ok(o),
        (_, Some((name, _, _))) => Err(path_error(path, format!("a number has no field {name:?}"))),
        (None, None) => Err(path_error(path, "empty request")),
    }
}

impl<'d> Builder<'d> {
    fn new(def: &'d MessageDefinition, budget: &'d std::cell::Cell<usize>) -> Self {
        Builder {
            def,
            budget,
            ops: Vec::new(),
            block: None,
        }
    }

    fn flush(&mut self) {
        if let Some((align, size, reads)) = self.block.take() {
            self.ops.push(Op::Fixed { align, size, reads });
        }
    }

    fn push(&mut self, op: Op) {
        self.flush();
        self.ops.push(op);
    }

    /// `n` consecutive primitives; each target takes every element or one.
    fn fixed(&mut self, prim: Primitive, n: usize, targets: &[(Option<usize>, u16)]) {
        if n == 0 {
            return;
        }
        let a = prim.size();
        let joins = matches!(&self.block, Some((align, _, _)) if a <= *align);
        if !joins {
            self.flush();
            self.block = Some((a, 0, Vec::new()));
        }
        if let Some((_, size, reads)) = &mut self.block {
            let start = size.div_ceil(a) * a;
            for i in 0..n {
                for &(pick, out) in targets {
                    if pick.is_none_or(|k| k == i) {
                        reads.push(Leaf {
                            offset: start + i * a,
                            prim,
                            out,
                        });
                    }
                }
            }
            *size = start + n * a;
        }
    }

    fn finish(mut self) -> Vec<Op> {
        self.flush();
        self.ops
    }

    fn message(
        &mut self,
        ty: &'d MessageType,
        want: WantRef<'_>,
        path: &str,
        depth: usize,
    ) -> Result<()> {
        if depth > MAX_DEPTH {
            return Err(path_error(
                path,
                format!("types nest deeper than {MAX_DEPTH} (a recursive definition?)"),
            ));
        }
        if let WantRef::Node(node) = want {
            for (name, _, _) in &node.children {
                if ty.field(name).is_none() {
                    let fields: Vec<&str> = ty.fields.iter().map(|f| f.name.as_str()).collect();
                    return Err(path_error(
                        path,
                        format!(
                            "{} has no field {name:?} (fields: {})",
                            ty.name,
                            fields.join(", ")
                        ),
                    ));
                }
            }
        }
        for field in &ty.fields {
            let left = self.budget.get();
            if left == 0 {
                return Err(path_error(
                    path,
                    format!("the type expands to more than {MAX_FIELDS} fields"),
                ));
            }
            self.budget.set(left - 1);
            let sub = if path.is_empty() {
                field.name.clone()
            } else {
                format!("{path}.{}", field.name)
            };
            let mut fw = FieldWant::nothing();
            match want {
                WantRef::Nothing => {}
                WantRef::All(o) | WantRef::Inherited(o) => fw.inherited = Some(o),
                WantRef::Node(node) => {
                    for (name, index, w) in &node.children {
                        if *name != field.name {
                            continue;
                        }
                        fw.indexed |= index.is_some();
                        match index {
                            Some(Index::At(k)) => fw.picks.push((*k, w)),
                            None | Some(Index::All) => fw.every.push(w),
                        }
                    }
                }
            }
            self.field(field, &fw, &sub, depth)?;
        }
        Ok(())
    }

    fn field(
        &mut self,
        field: &'d FieldDef,
        want: &FieldWant<'_>,
        path: &str,
        depth: usize,
    ) -> Result<()> {
        if want.indexed && field.array == ArrayKind::Single {
            return Err(path_error(path, "this field is not an array"));
        }
        if let ArrayKind::Fixed(n) = field.array {
            if let Some((k, _)) = want.picks.iter().find(|(k, _)| *k >= n) {
                return Err(path_error(
                    path,
                    format!("index {k} is out of range for an array of {n}"),
                ));
            }
        }
        let count = match field.array {
            ArrayKind::Single => Count::Fixed(1),
            ArrayKind::Fixed(n) => Count::Fixed(n),
            ArrayKind::Bounded(_) | ArrayKind::Unbounded => Count::Prefixed,
        };
        match &field.base {
            BaseType::Primitive(p) => {
                let mut targets = Vec::new();
                if let Some(o) = want.inherited {
                    targets.push((None, o));
                }
                for w in &want.every {
                    targets.push((None, leaf(w, path)?));
                }
                for (k, w) in &want.picks {
                    targets.push((Some(*k), leaf(w, path)?));
                }
                match count {
                    Count::Fixed(n) if n <= MAX_FIXED_LEAVES || targets.is_empty() => {
                        self.fixed(*p, n, &targets)
                    }
                    _ => self.push(Op::PrimSeq {
                        prim: *p,
                        count,
                        targets,
                    }),
                }
            }
            BaseType::String { .. } | BaseType::WString { .. } => {
                if want.explicit() {
                    return Err(path_error(path, "this field is text, not a number"));
                }
                if matches!(field.base, BaseType::WString { .. }) {
                    self.push(Op::Unsupported(format!(
                        "field {path} is a wstring, which this decoder does not read"
                    )));
                } else if field.array == ArrayKind::Single {
                    self.push(Op::Str);
                } else {
                    self.push(Op::StrSeq { count });
                }
            }
            BaseType::Message(t) => {
                let ty = self
                    .def
                    .types
                    .get(*t)
                    .ok_or_else(|| path_error(path, "dangling type reference"))?;
                let every = merge(path, &want.every)?;
                let default = match (want.inherited, &every) {
                    (Some(o), _) => WantRef::Inherited(o),
                    (None, Some(w)) => WantRef::of(w),
                    (None, None) => WantRef::Nothing,
                };
                if field.array == ArrayKind::Single {
                    return self.message(ty, default, path, depth + 1);
                }
                let mut body = Builder::new(self.def, self.budget);
                body.message(ty, default, path, depth + 1)?;
                let body = body.finish();
                let mut picks: Vec<(usize, Vec<Op>)> = Vec::new();
                let mut ks: Vec<usize> = want.picks.iter().map(|(k, _)| *k).collect();
                ks.sort_unstable();
                ks.dedup();
                for k in ks {
                    let mut wants: Vec<&Want> = want.every.clone();
                    wants.extend(want.picks.iter().filter(|(j, _)| *j == k).map(|(_, w)| *w));
                    let merged = merge(path, &wants)?;
                    let w = match (want.inherited, &merged) {
                        (Some(o), _) => WantRef::Inherited(o),
                        (None, Some(w)) => WantRef::of(w),
                        (None, None) => WantRef::Nothing,
                    };
                    let mut b = Builder::new(self.def, self.budget);
                    b.message(ty, w, path, depth + 1)?;
                    picks.push((k, b.finish()));
                }
                self.push(Op::StructSeq { count, body, picks });
            }
        }
        Ok(())
    }
}

impl CdrPlan {
    /// Compiles a plan that decodes the numbers under each of `requests`; request `i`'s
    /// values land in [`CdrValues::get(i)`](CdrValues::get), in wire order.
    ///
    /// A request may end at a number, an array of numbers, or a message (every number in
    /// it). Errors name the path when a field does not exist, is text, or is indexed
    /// without being an array.
    pub fn compile(def: &MessageDefinition, requests: &[FieldPath]) -> Result<CdrPlan> {
        let mut root = Want::default();
        for (i, path) in requests.iter().enumerate() {
            let out = u16::try_from(i)
                .map_err(|_| Error::invalid("requests", "at most 65535 field paths"))?;
            let mut node = &mut root;
            for seg in &path.segments {
                let pos = node
                    .children
                    .iter()
                    .position(|(n, ix, _)| *n == seg.name && *ix == seg.index);
                let pos = match pos {
                    Some(p) => p,
                    None => {
                        node.children
                            .push((seg.name.clone(), seg.index, Want::default()));
                        node.children.len() - 1
                    }
                };
                node = &mut node.children[pos].2;
            }
            if node.all.is_some() || !node.children.is_empty() {
                return Err(path_error(
                    &path.to_string(),
                    "overlaps another requested path",
                ));
            }
            node.all = Some(out);
        }
        let budget = std::cell::Cell::new(MAX_FIELDS);
        let mut b = Builder::new(def, &budget);
        b.message(def.root(), WantRef::of(&root), "", 0)?;
        let mut ops = b.finish();
        while ops.last().is_some_and(|op| !op.has_reads()) {
            ops.pop();
        }
        if let Some(Op::Fixed { size, reads, .. }) = ops.last_mut() {
            *size = reads
                .iter()
                .map(|l| l.offset + l.prim.size())
                .max()
                .unwrap_or(0);
        }
        if let Some(m) = ops.iter().find_map(Op::unsupported) {
            return Err(Error::Definition {
                type_name: def.root().name.clone(),
                message: m.to_string(),
            });
        }
        Ok(CdrPlan {
            ops,
            outputs: requests.len(),
        })
    }

    /// The number of requested paths.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// Decodes one CDR message (encapsulation header included) into `out`.
    pub fn decode(&self, message: &[u8], out: &mut CdrValues) -> Result<(), DecodeError> {
        out.reset(self.outputs);
        let Some((header, body)) = message.split_first_chunk::<4>() else {
            return Err(DecodeError::new(
                "message is shorter than the 4-byte CDR header",
            ));
        };
        let mut pos = 0;
        match [header[0], header[1]] {
            [0, 0] => exec::<Be>(&self.ops, body, &mut pos, &mut out.vals),
            [0, 1] => exec::<Le>(&self.ops, body, &mut pos, &mut out.vals),
            [a, b] => Err(DecodeError::new(format!(
                "CDR encapsulation {} is not supported (plain CDR, little or big endian, is)",
                encapsulation_name(u16::from_be_bytes([a, b]))
            ))),
        }
    }
}

fn encapsulation_name(kind: u16) -> String {
    let name = match kind {
        0x0002 => "PL_CDR_BE",
        0x0003 => "PL_CDR_LE",
        0x0006 => "CDR2_BE",
        0x0007 => "CDR2_LE",
        0x0008 => "D_CDR2_BE",
        0x0009 => "D_CDR2_LE",
        0x000a => "PL_CDR2_BE",
        0x000b => "PL_CDR2_LE",
        _ => return format!("0x{kind:04x}"),
    };
    format!("0x{kind:04x} ({name})")
}

trait Endian {
    fn u16(b: [u8; 2]) -> u16;
    fn u32(b: [u8; 4]) -> u32;
    fn u64(b: [u8; 8]) -> u64;
}

struct Le;
struct Be;

impl Endian for Le {
    #[inline(always)]
    fn u16(b: [u8; 2]) -> u16 {
        u16::from_le_bytes(b)
    }
    #[inline(always)]
    fn u32(b: [u8; 4]) -> u32 {
        u32::from_le_bytes(b)
    }
    #[inline(always)]
    fn u64(b: [u8; 8]) -> u64 {
        u64::from_le_bytes(b)
    }
}

impl Endian for Be {
    #[inline(always)]
    fn u16(b: [u8; 2]) -> u16 {
        u16::from_be_bytes(b)
    }
    #[inline(always)]
    fn u32(b: [u8; 4]) -> u32 {
        u32::from_be_bytes(b)
    }
    #[inline(always)]
    fn u64(b: [u8; 8]) -> u64 {
        u64::from_be_bytes(b)
    }
}

#[inline(always)]
fn arr<const N: usize>(s: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    if let Some(src) = s.get(..N) {
        a.copy_from_slice(src);
    }
    a
}

/// Reads one primitive from the start of `s` (which holds at least its size).
#[inline(always)]
fn read<E: Endian>(prim: Primitive, s: &[u8]) -> f64 {
    match prim {
        Primitive::Bool | Primitive::Byte | Primitive::Char | Primitive::Uint8 => {
            f64::from(s.first().copied().unwrap_or(0))
        }
        Primitive::Int8 => f64::from(s.first().copied().unwrap_or(0) as i8),
        Primitive::Int16 => f64::from(E::u16(arr(s)) as i16),
        Primitive::Uint16 => f64::from(E::u16(arr(s))),
        Primitive::Int32 => f64::from(E::u32(arr(s)) as i32),
        Primitive::Uint32 => f64::from(E::u32(arr(s))),
        Primitive::Int64 => E::u64(arr(s)) as i64 as f64,
        Primitive::Uint64 => E::u64(arr(s)) as f64,
        Primitive::Float32 => f64::from(f32::from_bits(E::u32(arr(s)))),
        Primitive::Float64 => f64::from_bits(E::u64(arr(s))),
    }
}

#[inline(always)]
fn align_up(pos: usize, a: usize) -> usize {
    (pos + a - 1) & !(a - 1)
}

fn truncated(what: &str, at: usize) -> DecodeError {
    DecodeError::new(format!("message ends inside {what} at byte {}", at + 4))
}

#[inline(always)]
fn take<'a>(
    b: &'a [u8],
    pos: &mut usize,
    align: usize,
    n: usize,
    what: &str,
) -> Result<&'a [u8], DecodeError> {
    let start = align_up(*pos, align);
    let s = start
        .checked_add(n)
        .and_then(|end| b.get(start..end))
        .ok_or_else(|| truncated(what, start))?;
    *pos = start + n;
    Ok(s)
}

#[inline(always)]
fn count<E: Endian>(b: &[u8], pos: &mut usize, c: Count) -> Result<usize, DecodeError> {
    match c {
        Count::Fixed(n) => Ok(n),
        Count::Prefixed => Ok(E::u32(arr(take(b, pos, 4, 4, "a sequence length")?)) as usize),
    }
}

fn push_all<E: Endian>(prim: Primitive, s: &[u8], out: &mut Vec<f64>) {
    let n = prim.size();
    out.reserve(s.len() / n);
    match prim {
        Primitive::Float64 => out.extend(s.chunks_exact(8).map(|c| f64::from_bits(E::u64(arr(c))))),
        Primitive::Float32 => out.extend(
            s.chunks_exact(4)
                .map(|c| f64::from(f32::from_bits(E::u32(arr(c))))),
        ),
        _ => out.extend(s.chunks_exact(n).map(|c| read::<E>(prim, c))),
    }
}

fn exec<E: Endian>(
    ops: &[Op],
    b: &[u8],
    pos: &mut usize,
    out: &mut [Vec<f64>],
) -> Result<(), DecodeError> {
    for op in ops {
        match op {
            Op::Fixed { align, size, reads } => {
                let s = take(b, pos, *align, *size, "a field")?;
                for leaf in reads {
                    let v = read::<E>(leaf.prim, s.get(leaf.offset..).unwrap_or(&[]));
                    if let Some(o) = out.get_mut(usize::from(leaf.out)) {
                        o.push(v);
                    }
                }
            }
            Op::Str => {
                let n = E::u32(arr(take(b, pos, 4, 4, "a string length")?)) as usize;
                take(b, pos, 1, n, "a string")?;
            }
            Op::PrimSeq {
                prim,
                count: c,
                targets,
            } => {
                let n = count::<E>(b, pos, *c)?;
                if n == 0 {
                    if let Some((Some(k), _)) = targets.iter().find(|(k, _)| k.is_some()) {
                        return Err(DecodeError::new(format!(
                            "index {k} is out of range for an empty array"
                        )));
                    }
                    continue;
                }
                let size = prim.size();
                let bytes = n
                    .checked_mul(size)
                    .ok_or_else(|| truncated("an array", *pos))?;
                let s = take(b, pos, size, bytes, "an array")?;
                for &(pick, o) in targets {
                    let Some(dst) = out.get_mut(usize::from(o)) else {
                        continue;
                    };
                    match pick {
                        None => push_all::<E>(*prim, s, dst),
                        Some(k) if k < n => {
                            dst.push(read::<E>(*prim, s.get(k * size..).unwrap_or(&[])))
                        }
                        Some(k) => {
                            return Err(DecodeError::new(format!(
                                "index {k} is out of range for an array of {n}"
                            )));
                        }
                    }
                }
            }
            Op::StrSeq { count: c } => {
                let n = count::<E>(b, pos, *c)?;
                if n > b.len().saturating_sub(*pos) / 4 {
                    return Err(truncated("a string array", *pos));
                }
                for _ in 0..n {
                    let len = E::u32(arr(take(b, pos, 4, 4, "a string length")?)) as usize;
                    take(b, pos, 1, len, "a string")?;
                }
            }
            Op::StructSeq {
                count: c,
                body,
                picks,
            } => {
                let n = count::<E>(b, pos, *c)?;
                if let Some((k, _)) = picks.iter().find(|(k, _)| *k >= n) {
                    return Err(DecodeError::new(format!(
                        "index {k} is out of range for an array of {n}"
                    )));
                }
                if body.is_empty() && picks.is_empty() {
                    continue; // elements without bytes on the wire
                }
                if n > b.len().saturating_sub(*pos) {
                    return Err(truncated("an array of messages", *pos));
                }
                for i in 0..n {
                    let ops = picks
                        .iter()
                        .find(|(k, _)| *k == i)
                        .map_or(body.as_slice(), |(_, ops)| ops.as_slice());
                    exec::<E>(ops, b, pos, out)?;
                }
            }
            Op::Unsupported(m) => return Err(DecodeError::new(m.clone())),
        }
    }
    Ok(())
}

/// What a field path points at.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Target<'d> {
    /// A message (one, or an element picked by an index).
    Message(&'d MessageType),
    /// Messages of an array.
    Messages(&'d MessageType),
    /// One number.
    Number,
    /// An array of numbers, with its length when fixed.
    Numbers(Option<usize>),
    /// Text.
    Text,
}

/// Follows `path` through `def`'s types.
pub(crate) fn resolve<'d>(def: &'d MessageDefinition, path: &FieldPath) -> Result<Target<'d>> {
    let mut ty = def.root();
    let text = path.to_string();
    let n = path.segments.len();
    for (i, seg) in path.segments.iter().enumerate() {
        let field = ty.field(&seg.name).ok_or_else(|| {
            let fields: Vec<&str> = ty.fields.iter().map(|f| f.name.as_str()).collect();
            path_error(
                &text,
                format!(
                    "{} has no field {:?} (fields: {})",
                    ty.name,
                    seg.name,
                    fields.join(", ")
                ),
            )
        })?;
        if seg.index.is_some() && field.array == ArrayKind::Single {
            return Err(path_error(&text, format!("{} is not an array", seg.name)));
        }
        let element = matches!(seg.index, Some(Index::At(_))) || field.array == ArrayKind::Single;
        let last = i + 1 == n;
        match &field.base {
            BaseType::Message(t) => {
                let next = def
                    .types
                    .get(*t)
                    .ok_or_else(|| path_error(&text, "dangling type reference"))?;
                if last {
                    return Ok(if element {
                        Target::Message(next)
                    } else {
                        Target::Messages(next)
                    });
                }
                ty = next;
            }
            base => {
                if !last {
                    return Err(path_error(&text, format!("{} has no fields", seg.name)));
                }
                return Ok(match base {
                    BaseType::Primitive(_) if element => Target::Number,
                    BaseType::Primitive(_) => Target::Numbers(match field.array {
                        ArrayKind::Fixed(n) => Some(n),
                        _ => None,
                    }),
                    _ => Target::Text,
                });
            }
        }
    }
    Ok(Target::Message(ty))
}
