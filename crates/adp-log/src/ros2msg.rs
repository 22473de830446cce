//! ROS 2 message definitions in the `ros2msg` schema encoding, parsed without ROS.
//!
//! An MCAP schema record of a ROS 2 log holds the root type's `.msg` text followed by every
//! type it uses, each introduced by a line of `=` characters and a `MSG: pkg/Type` (or
//! `MSG: pkg/msg/Type`) line. This module parses that text into a [`MessageDefinition`]:
//! primitives, strings (bounded or not), fixed, bounded and unbounded arrays, nested types.
//! Constants are skipped and default values ignored. References resolve like `rosidl`
//! does: `pkg/Type` and `pkg/msg/Type` are the same type, a bare `Type` is looked up in the
//! referring type's package, and a bare `Header` means `std_msgs/Header`.
//! `builtin_interfaces/Time` and `Duration` (and ROS 1's `time`/`duration`) are known even
//! when the text omits them. A type with no fields gets the one `uint8` field that ROS 2
//! serializes for empty messages.

use std::collections::HashMap;

use crate::error::{Error, Result};

/// A primitive field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Primitive {
    /// `bool` (one byte).
    Bool,
    /// `byte` (an octet).
    Byte,
    /// `char` (an unsigned octet in ROS 2).
    Char,
    /// `int8`.
    Int8,
    /// `uint8`.
    Uint8,
    /// `int16`.
    Int16,
    /// `uint16`.
    Uint16,
    /// `int32`.
    Int32,
    /// `uint32`.
    Uint32,
    /// `int64`.
    Int64,
    /// `uint64`.
    Uint64,
    /// `float32`.
    Float32,
    /// `float64`.
    Float64,
}

impl Primitive {
    /// The `.msg` name of the type.
    pub fn name(self) -> &'static str {
        match self {
            Primitive::Bool => "bool",
            Primitive::Byte => "byte",
            Primitive::Char => "char",
            Primitive::Int8 => "int8",
            Primitive::Uint8 => "uint8",
            Primitive::Int16 => "int16",
            Primitive::Uint16 => "uint16",
            Primitive::Int32 => "int32",
            Primitive::Uint32 => "uint32",
            Primitive::Int64 => "int64",
            Primitive::Uint64 => "uint64",
            Primitive::Float32 => "float32",
            Primitive::Float64 => "float64",
        }
    }

    /// Size in bytes; CDR aligns the value to this size.
    pub fn size(self) -> usize {
        match self {
            Primitive::Bool
            | Primitive::Byte
            | Primitive::Char
            | Primitive::Int8
            | Primitive::Uint8 => 1,
            Primitive::Int16 | Primitive::Uint16 => 2,
            Primitive::Int32 | Primitive::Uint32 | Primitive::Float32 => 4,
            Primitive::Int64 | Primitive::Uint64 | Primitive::Float64 => 8,
        }
    }

    fn from_name(name: &str) -> Option<Primitive> {
        Some(match name {
            "bool" => Primitive::Bool,
            "byte" => Primitive::Byte,
            "char" => Primitive::Char,
            "int8" => Primitive::Int8,
            "uint8" => Primitive::Uint8,
            "int16" => Primitive::Int16,
            "uint16" => Primitive::Uint16,
            "int32" => Primitive::Int32,
            "uint32" => Primitive::Uint32,
            "int64" => Primitive::Int64,
            "uint64" => Primitive::Uint64,
            "float32" => Primitive::Float32,
            "float64" => Primitive::Float64,
            _ => return None,
        })
    }
}

/// The element type of a field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseType {
    /// A primitive.
    Primitive(Primitive),
    /// `string` or `string<=N`.
    String {
        /// The bound, if any.
        bound: Option<usize>,
    },
    /// `wstring` or `wstring<=N`.
    WString {
        /// The bound, if any.
        bound: Option<usize>,
    },
    /// A nested message type: an index into [`MessageDefinition::types`].
    Message(usize),
}

/// Whether a field is one value or an array, and of which kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArrayKind {
    /// One value.
    Single,
    /// `T[N]`: exactly N values, no length on the wire.
    Fixed(usize),
    /// `T[<=N]`: a sequence of at most N values.
    Bounded(usize),
    /// `T[]`: a sequence.
    Unbounded,
}

/// One field of a message type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDef {
    /// The field's name.
    pub name: String,
    /// Its element type.
    pub base: BaseType,
    /// One value or an array.
    pub array: ArrayKind,
}

/// A message type: its full name and fields in wire order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageType {
    /// The type's name as `pkg/Type`.
    pub name: String,
    /// Fields in declaration (and wire) order.
    pub fields: Vec<FieldDef>,
}

impl MessageType {
    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&FieldDef> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// A parsed, resolved message definition: the root type and every type it uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageDefinition {
    /// The types; `types[0]` is the root. [`BaseType::Message`] indexes into this.
    pub types: Vec<MessageType>,
}

/// The largest array size or bound accepted.
const MAX_FIXED_ARRAY: usize = 1 << 24;

impl MessageDefinition {
    /// Parses the `ros2msg` text of the schema called `schema_name`
    /// (e.g. `geometry_msgs/msg/PoseStamped`).
    ///
    /// ```
    /// use adp_log::ros2msg::{MessageDefinition, BaseType, Primitive};
    /// let text = "geometry_msgs/Point position\n\
    ///             ================================================================================\n\
    ///             MSG: geometry_msgs/Point\n\
    ///             float64 x\nfloat64 y\nfloat64 z\n";
    /// let def = MessageDefinition::parse("my_msgs/msg/Probe", text)?;
    /// let point = &def.types[1];
    /// assert_eq!(point.name, "geometry_msgs/Point");
    /// assert_eq!(point.fields[2].base, BaseType::Primitive(Primitive::Float64));
    /// # Ok::<(), adp_log::Error>(())
    /// ```
    pub fn parse(schema_name: &str, text: &str) -> Result<MessageDefinition> {
        let root_name = normalize(schema_name).ok_or_else(|| Error::Definition {
            type_name: schema_name.into(),
            message: "a ROS 2 type name looks like pkg/msg/Type".into(),
        })?;
        let sections = split_sections(&root_name, text)?;
        let mut by_name: HashMap<String, usize> = HashMap::new();
        for (i, s) in sections.iter().enumerate() {
            // The first definition of a name wins, as in rosbag2's readers.
            by_name.entry(s.name.clone()).or_insert(i);
        }
        Resolver {
            sections: &sections,
            by_name,
            out_index: HashMap::new(),
            types: Vec::new(),
        }
        .run()
    }

    /// The root type.
    pub fn root(&self) -> &MessageType {
        &self.types[0]
    }
}

/// `pkg/msg/Type` or `pkg/Type` → `pkg/Type`.
fn normalize(name: &str) -> Option<String> {
    let name = name.trim();
    let parts: Vec<&str> = name.split('/').collect();
    let (pkg, ty) = match parts.as_slice() {
        [pkg, ty] => (*pkg, *ty),
        [pkg, _kind, ty] => (*pkg, *ty),
        _ => return None,
    };
    let ok = |s: &str| {
        !s.is_empty()
            && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !s.starts_with(|c: char| c.is_ascii_digit())
    };
    (ok(pkg) && ok(ty)).then(|| format!("{pkg}/{ty}"))
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

struct Section<'a> {
    name: String,
    lines: Vec<(usize, &'a str)>,
}

fn is_separator(line: &str) -> bool {
    let t = line.trim();
    t.len() >= 3 && t.bytes().all(|b| b == b'=')
}

fn split_sections<'a>(root_name: &str, text: &'a str) -> Result<Vec<Section<'a>>> {
    let mut sections = vec![Section {
        name: root_name.to_string(),
        lines: Vec::new(),
    }];
    let mut lines = text.lines().enumerate().peekable();
    while let Some((no, line)) = lines.next() {
        if !is_separator(line) {
            if let Some(s) = sections.last_mut() {
                s.lines.push((no + 1, line));
            }
            continue;
        }
        // The next non-empty line names the type.
        let header = loop {
            match lines.next() {
                Some((_, l)) if l.trim().is_empty() => continue,
                Some((hno, l)) => break Some((hno, l.trim())),
                None => break None,
            }
        };
        let Some((hno, header)) = header else {
            break; // a trailing separator
        };
        let name = if let Some(rest) = header.strip_prefix("MSG:") {
            rest.trim()
        } else if header.starts_with("IDL:") {
            return Err(Error::Definition {
                type_name: root_name.into(),
                message: format!("line {}: IDL definitions are not supported", hno + 1),
            });
        } else {
            return Err(Error::Definition {
                type_name: root_name.into(),
                message: format!(
                    "line {}: expected `MSG: pkg/Type` after a separator, found {header:?}",
                    hno + 1
                ),
            });
        };
        let name = normalize(name).ok_or_else(|| Error::Definition {
            type_name: root_name.into(),
            message: format!("line {}: bad type name {name:?}", hno + 1),
        })?;
        sections.push(Section {
            name,
            lines: Vec::new(),
        });
    }
    Ok(sections)
}

/// A field whose nested type is still a name.
enum RawBase {
    Resolved(BaseType),
    Named(String),
    Builtin(&'static str),
}

struct RawField {
    name: String,
    base: RawBase,
    array: ArrayKind,
}

fn definition_error(type_name: &str, line: usize, message: impl Into<String>) -> Error {
    Error::Definition {
        type_name: type_name.into(),
        message: format!("line {line}: {}", message.into()),
    }
}

fn parse_bound(type_name: &str, line: usize, text: &str) -> Result<usize> {
    text.trim()
        .parse::<usize>()
        .ok()
        .filter(|&n| n <= MAX_FIXED_ARRAY)
        .ok_or_else(|| definition_error(type_name, line, format!("bad bound {text:?}")))
}

/// Parses one line; `None` for blank lines, comments and constants.
fn parse_line(type_name: &str, line_no: usize, line: &str) -> Result<Option<RawField>> {
    let line = match line.find('#') {
        Some(i) => &line[..i],
        None => line,
    };
    let line = line.trim();
    if line.is_empty() {
        return Ok(None);
    }
    let (ty, rest) = match line.find(char::is_whitespace) {
        Some(i) => (&line[..i], line[i..].trim_start()),
        None => {
            return Err(definition_error(
                type_name,
                line_no,
                format!("expected `type name`, found {line:?}"),
            ));
        }
    };
    let name_end = rest
        .find(|c: char| c.is_whitespace() || c == '=')
        .unwrap_or(rest.len());
    let name = &rest[..name_end];
    if rest[name_end..].trim_start().starts_with('=') {
        return Ok(None); // a constant
    }
    let valid_name = !name.is_empty()
        && name.starts_with(|c: char| c.is_ascii_alphabetic())
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !valid_name {
        return Err(definition_error(
            type_name,
            line_no,
            format!("bad field name {name:?}"),
        ));
    }
    let (base, array) = match ty.find('[') {
        Some(i) => (&ty[..i], &ty[i..]),
        None => (ty, ""),
    };
    let array = match array {
        "" => ArrayKind::Single,
        "[]" => ArrayKind::Unbounded,
        a => {
            let inner = a
                .strip_prefix('[')
                .and_then(|a| a.strip_suffix(']'))
                .ok_or_else(|| {
                    definition_error(type_name, line_no, format!("bad array type {ty:?}"))
                })?;
            match inner.strip_prefix("<=") {
                Some(n) => ArrayKind::Bounded(parse_bound(type_name, line_no, n)?),
                None => ArrayKind::Fixed(parse_bound(type_name, line_no, inner)?),
            }
        }
    };
    let string_bound = |prefix: &str| -> Result<Option<Option<usize>>> {
        match base.strip_prefix(prefix) {
            Some("") => Ok(Some(None)),
            Some(b) => match b.strip_prefix("<=") {
                Some(n) => Ok(Some(Some(parse_bound(type_name, line_no, n)?))),
                None => Ok(None),
            },
            None => Ok(None),
        }
    };
    let base = if let Some(p) = Primitive::from_name(base) {
        RawBase::Resolved(BaseType::Primitive(p))
    } else if let Some(bound) = string_bound("wstring")? {
        RawBase::Resolved(BaseType::WString { bound })
    } else if let Some(bound) = string_bound("string")? {
        RawBase::Resolved(BaseType::String { bound })
    } else if base == "time" {
        RawBase::Builtin("builtin_interfaces/Time")
    } else if base == "duration" {
        RawBase::Builtin("builtin_interfaces/Duration")
    } else if base
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        && !base.is_empty()
    {
        RawBase::Named(base.to_string())
    } else {
        return Err(definition_error(
            type_name,
            line_no,
            format!("bad type {base:?}"),
        ));
    };
    Ok(Some(RawField {
        name: name.to_string(),
        base,
        array,
    }))
}

const BUILTIN_TIME: &str = "int32 sec\nuint32 nanosec\n";

struct Resolver<'s, 'a> {
    sections: &'s [Section<'a>],
    by_name: HashMap<String, usize>,
    /// Full name → index in `types`.
    out_index: HashMap<String, usize>,
    types: Vec<MessageType>,
}

enum Source<'s, 'a> {
    Section(&'s Section<'a>),
    Builtin(&'static str),
}

impl Resolver<'_, '_> {
    fn run(mut self) -> Result<MessageDefinition> {
        let root = self.sections[0].name.clone();
        let mut queue = vec![root.clone()];
        self.out_index.insert(root, 0);
        self.types.push(MessageType {
            name: String::new(),
            fields: Vec::new(),
        });
        while let Some(name) = queue.pop() {
            let idx = self.out_index[&name];
            let source = match self.by_name.get(&name) {
                Some(&i) => Source::Section(&self.sections[i]),
                None => Source::Builtin(BUILTIN_TIME),
            };
            let raw = match source {
                Source::Section(s) => {
                    let mut fields = Vec::new();
                    for (no, line) in &s.lines {
                        if let Some(f) = parse_line(&name, *no, line)? {
                            fields.push(f);
                        }
                    }
                    fields
                }
                Source::Builtin(text) => text
                    .lines()
                    .enumerate()
                    .filter_map(|(no, l)| parse_line(&name, no + 1, l).transpose())
                    .collect::<Result<Vec<_>>>()?,
            };
            let mut fields = Vec::with_capacity(raw.len().max(1));
            for f in raw {
                let base = match f.base {
                    RawBase::Resolved(b) => b,
                    RawBase::Named(n) => {
                        let full = self.lookup(&name, &n)?;
                        BaseType::Message(self.index_of(full, &mut queue))
                    }
                    RawBase::Builtin(full) => {
                        BaseType::Message(self.index_of(full.to_string(), &mut queue))
                    }
                };
                fields.push(FieldDef {
                    name: f.name,
                    base,
                    array: f.array,
                });
            }
            if fields.is_empty() {
                // ROS 2 serializes an empty message as one placeholder byte.
                fields.push(FieldDef {
                    name: "structure_needs_at_least_one_member".into(),
                    base: BaseType::Primitive(Primitive::Uint8),
                    array: ArrayKind::Single,
                });
            }
            self.types[idx] = MessageType { name, fields };
        }
        Ok(MessageDefinition { types: self.types })
    }

    fn index_of(&mut self, full: String, queue: &mut Vec<String>) -> usize {
        if let Some(&i) = self.out_index.get(&full) {
            return i;
        }
        let i = self.types.len();
        self.types.push(MessageType {
            name: String::new(),
            fields: Vec::new(),
        });
        self.out_index.insert(full.clone(), i);
        queue.push(full);
        i
    }

    /// Resolves a type reference made inside `referrer`.
    fn lookup(&self, referrer: &str, reference: &str) -> Result<String> {
        let known = |n: &str| self.by_name.contains_key(n);
        let builtin =
            |n: &str| matches!(n, "builtin_interfaces/Time" | "builtin_interfaces/Duration");
        if reference.contains('/') {
            if let Some(full) = normalize(reference) {
                if known(&full) || builtin(&full) {
                    return Ok(full);
                }
            }
        } else {
            let local = format!("{}/{reference}", package_of(referrer));
            if known(&local) {
                return Ok(local);
            }
            if reference == "Header" && known("std_msgs/Header") {
                return Ok("std_msgs/Header".into());
            }
            let suffix = format!("/{reference}");
            let mut candidates = self.by_name.keys().filter(|k| k.ends_with(&suffix));
            if let (Some(only), None) = (candidates.next(), candidates.next()) {
                return Ok(only.clone());
            }
        }
        Err(Error::Definition {
            type_name: referrer.into(),
            message: format!("type {reference:?} is used but not defined"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines() {
        let f = |l: &str| parse_line("t/T", 1, l).unwrap();
        assert!(f("   # only a comment").is_none());
        assert!(f("int32 X=5").is_none());
        assert!(f("string S = \"a # b\"").is_none());
        assert!(f("string S=\"#\"").is_none());
        let x = f("float64[<=3] values [1.0, 2.0] # default").unwrap();
        assert_eq!(x.name, "values");
        assert_eq!(x.array, ArrayKind::Bounded(3));
        let s = f("string<=10[4] names").unwrap();
        assert!(matches!(
            s.base,
            RawBase::Resolved(BaseType::String { bound: Some(10) })
        ));
        assert_eq!(s.array, ArrayKind::Fixed(4));
        assert!(parse_line("t/T", 1, "int32").is_err());
        assert!(parse_line("t/T", 1, "int32[x] a").is_err());
        assert!(parse_line("t/T", 1, "in$t a").is_err());
    }

    #[test]
    fn names() {
        assert_eq!(
            normalize("std_msgs/msg/Header").as_deref(),
            Some("std_msgs/Header")
        );
        assert_eq!(
            normalize("std_msgs/Header").as_deref(),
            Some("std_msgs/Header")
        );
        assert_eq!(normalize("Header"), None);
        assert_eq!(normalize("a/b/c/d"), None);
    }

    #[test]
    fn undefined_type_is_an_error() {
        let e = MessageDefinition::parse("a/msg/B", "c/D field\n").unwrap_err();
        assert!(e.to_string().contains("not defined"), "{e}");
    }

    #[test]
    fn empty_type_gets_placeholder() {
        let def = MessageDefinition::parse("std_msgs/msg/Empty", "# nothing\n").unwrap();
        assert_eq!(def.root().fields.len(), 1);
        assert_eq!(
            def.root().fields[0].base,
            BaseType::Primitive(Primitive::Uint8)
        );
    }
}
