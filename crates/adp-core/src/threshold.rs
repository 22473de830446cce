//! The thresholds a rule compares δ with (SPEC §3): [`Threshold`] is the one table of
//! them (name, meaning, the side of δ each bounds), [`Thresholds`] a decision's values.
//!
//! Everything that shows thresholds reads this table: the log format's `adp.GateDecision`
//! schema, JSON Lines and CSV, the table and the figure, the audit, the wheel's
//! `Decision.thresholds` and its columns. A rule names its own, in its column order
//! ([`Rule::thresholds`](crate::rule::Rule::thresholds)), so a new threshold is one
//! variant here and nothing anywhere else.
//!
//! ```
//! use adp_core::{Threshold, Thresholds};
//!
//! let t = Thresholds::default().with(Threshold::Max, 0.3).with(Threshold::Min, 0.1);
//! assert_eq!(t.get(Threshold::Max), Some(0.3));
//! assert_eq!((t.upper(), t.lower()), (Some(0.3), Some(0.1)));
//! assert_eq!("ema".parse::<Threshold>().unwrap().meaning(), "ema of δ");
//! assert_eq!(
//!     serde_json::to_string(&t).unwrap(),
//!     r#"{"mean":null,"ema":null,"max":0.3,"min":0.1}"#
//! );
//! ```

use std::fmt;

use serde::de::{self, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use strum::{Display, EnumCount, EnumString, IntoStaticStr, VariantArray};

/// Which side of δ a threshold bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// δ reaching it prunes (`max`).
    Upper,
    /// δ below it keeps full vision (`min`).
    Lower,
    /// Both: δ reaching it prunes, δ below it keeps full vision (`mean`, `ema`).
    Both,
}

/// A threshold δ is compared with: the table of every threshold any rule has, in column
/// order (the order of the log format, CSV columns and the wheel's columns).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Display,
    EnumString,
    IntoStaticStr,
    VariantArray,
    EnumCount,
)]
#[strum(serialize_all = "lowercase")]
pub enum Threshold {
    /// The cumulative mean of δ (`mean` rule).
    Mean,
    /// The exponential moving average `m_i` of δ (`ema` rule).
    Ema,
    /// `max(P)` over the previous deltas (`extrema` rule).
    Max,
    /// `min(P)` over the previous deltas (`extrema` rule).
    Min,
    /// Half the cumulative mean of δ: the threshold of the test-only `probe` rule (feature
    /// `probe-rule`), which proves that a threshold defined here reaches every output.
    #[cfg(feature = "probe-rule")]
    Probe,
}

impl Threshold {
    /// Every threshold, in column order.
    pub const ALL: &'static [Threshold] = <Threshold as VariantArray>::VARIANTS;

    /// The name: the key in logs, JSON and dicts, the column title (`"max"`).
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// What it is, in a few words, for legends and help texts (`"max of previous δ"`).
    pub fn meaning(self) -> &'static str {
        match self {
            Threshold::Mean => "mean of δ",
            Threshold::Ema => "ema of δ",
            Threshold::Max => "max of previous δ",
            Threshold::Min => "min of previous δ",
            #[cfg(feature = "probe-rule")]
            Threshold::Probe => "half the mean of δ",
        }
    }

    /// The side of δ it bounds.
    pub fn side(self) -> Side {
        match self {
            Threshold::Max => Side::Upper,
            Threshold::Min => Side::Lower,
            Threshold::Mean | Threshold::Ema => Side::Both,
            #[cfg(feature = "probe-rule")]
            Threshold::Probe => Side::Both,
        }
    }

    /// Its position in [`Threshold::ALL`].
    fn index(self) -> usize {
        self as usize
    }
}

/// The thresholds δ was compared with: a value per [`Threshold`], `None` where the rule
/// has none. Serialised as an object of every threshold's name, in table order, `null`
/// where absent; read back from such an object (a missing name is `None`, an unknown one
/// is skipped, a repeated one an error).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Thresholds([Option<f64>; Threshold::COUNT]);

impl Thresholds {
    /// The value of `threshold`.
    pub fn get(&self, threshold: Threshold) -> Option<f64> {
        self.0[threshold.index()]
    }

    /// Sets the value of `threshold`.
    pub fn set(&mut self, threshold: Threshold, value: Option<f64>) {
        self.0[threshold.index()] = value;
    }

    /// These thresholds with `threshold` at `value`.
    #[must_use]
    pub fn with(mut self, threshold: Threshold, value: f64) -> Self {
        self.set(threshold, Some(value));
        self
    }

    /// Every threshold and its value, in table order.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = (Threshold, Option<f64>)> + '_ {
        Threshold::ALL.iter().map(|&t| (t, self.get(t)))
    }

    /// The values present.
    pub fn values(&self) -> impl Iterator<Item = f64> + '_ {
        self.0.iter().flatten().copied()
    }

    /// The threshold above which δ prunes: an upper one (`max`), else one that bounds
    /// both sides (`ema`, `mean`; the later in the table first, should a record hold
    /// several).
    pub fn upper(&self) -> Option<f64> {
        self.bound(Side::Upper)
    }

    /// The threshold below which δ keeps full vision: a lower one (`min`), else one that
    /// bounds both sides, as for [`upper`](Self::upper).
    pub fn lower(&self) -> Option<f64> {
        self.bound(Side::Lower)
    }

    fn bound(&self, side: Side) -> Option<f64> {
        let of = |wanted: Side| {
            self.iter()
                .rev()
                .find_map(|(t, v)| v.filter(|_| t.side() == wanted))
        };
        of(side).or_else(|| of(Side::Both))
    }
}

impl Serialize for Thresholds {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(Threshold::COUNT))?;
        for (t, v) in self.iter() {
            map.serialize_entry(t.name(), &v)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Thresholds {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        // A struct whose fields are the table's (an object, or an array in table order, as
        // serde reads a struct), not listed here: the visitor knows them.
        deserializer.deserialize_struct("Thresholds", &[], ThresholdsVisitor)
    }
}

struct ThresholdsVisitor;

impl<'de> Visitor<'de> for ThresholdsVisitor {
    type Value = Thresholds;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an object of thresholds by name")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Thresholds, A::Error> {
        let mut out = Thresholds::default();
        let mut seen = [false; Threshold::COUNT];
        while let Some(key) = map.next_key::<std::borrow::Cow<'de, str>>()? {
            match key.parse::<Threshold>() {
                Ok(t) => {
                    if std::mem::replace(&mut seen[t.index()], true) {
                        return Err(de::Error::duplicate_field(t.name()));
                    }
                    out.set(t, map.next_value()?);
                }
                Err(_) => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        Ok(out)
    }

    /// The values in table order (as serde reads a struct from an array).
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Thresholds, A::Error> {
        let mut out = Thresholds::default();
        for (i, &t) in Threshold::ALL.iter().enumerate() {
            let v = seq
                .next_element()?
                .ok_or_else(|| de::Error::invalid_length(i, &self))?;
            out.set(t, v);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_names_each_threshold_once() {
        let names: Vec<&str> = Threshold::ALL.iter().map(|t| t.name()).collect();
        let mut unique = names.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
        for &t in Threshold::ALL {
            assert_eq!(t.name().parse::<Threshold>(), Ok(t));
            assert_eq!(t.to_string(), t.name());
            assert!(!t.meaning().is_empty());
        }
        assert_eq!(&names[..4], ["mean", "ema", "max", "min"]);
    }

    #[test]
    fn serialised_as_every_name_in_order() {
        let t = Thresholds::default().with(Threshold::Ema, 0.25);
        let v = serde_json::to_value(t).unwrap();
        let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
        assert_eq!(keys.len(), Threshold::COUNT);
        assert_eq!(v["ema"], 0.25);
        assert!(v["max"].is_null());
        let text = serde_json::to_string(&t).unwrap();
        assert!(text.starts_with(r#"{"mean":null,"ema":0.25,"max":null,"min":null"#));
        assert_eq!(serde_json::from_str::<Thresholds>(&text).unwrap(), t);
    }

    #[test]
    fn read_leniently_but_never_twice() {
        let t: Thresholds = serde_json::from_str(r#"{"max": 0.2, "median": 1.0}"#).unwrap();
        assert_eq!(t, Thresholds::default().with(Threshold::Max, 0.2));
        let e = serde_json::from_str::<Thresholds>(r#"{"max": 0.2, "max": 0.3}"#).unwrap_err();
        assert!(e.to_string().contains("duplicate field `max`"), "{e}");
        assert!(serde_json::from_str::<Thresholds>(r#"{"max": "high"}"#).is_err());
        // An array in table order, as serde reads a struct.
        let mut values = vec![serde_json::Value::Null; Threshold::COUNT];
        values[Threshold::Min.index()] = 0.1.into();
        let seq: Thresholds = serde_json::from_value(values.into()).unwrap();
        assert_eq!(seq, Thresholds::default().with(Threshold::Min, 0.1));
        assert!(serde_json::from_str::<Thresholds>("[null]").is_err());
    }

    #[test]
    fn upper_and_lower_by_side() {
        let none = Thresholds::default();
        assert_eq!((none.upper(), none.lower()), (None, None));
        let ema = Thresholds::default().with(Threshold::Ema, 0.5);
        assert_eq!((ema.upper(), ema.lower()), (Some(0.5), Some(0.5)));
        // A hand-made record with several: one-sided first, then ema before mean.
        let many = ema.with(Threshold::Mean, 0.4).with(Threshold::Max, 0.9);
        assert_eq!((many.upper(), many.lower()), (Some(0.9), Some(0.5)));
    }
}
