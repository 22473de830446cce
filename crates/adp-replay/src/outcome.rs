//! How a replay ended, short of an error, and the exit code `adp-cli` gives it.

/// The outcome of a command that ran to its end, named `success`, `mismatch`,
/// `damaged` or `failed` (`Display`, as an episode's row names it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, strum::Display, strum::IntoStaticStr)]
#[strum(serialize_all = "lowercase")]
pub enum Outcome {
    /// Everything replayed and, when audited, agreed (exit 0).
    Success,
    /// The audit found a mismatch (exit 1).
    Mismatch,
    /// A file was damaged; what was intact was replayed (exit 3).
    Damaged,
    /// With several files: at least one could not be replayed (exit 2).
    Failed,
}

impl Outcome {
    /// The exit code of `adp-cli` (its `--help` lists them).
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Success => 0,
            Outcome::Mismatch => 1,
            Outcome::Failed => 2,
            Outcome::Damaged => 3,
        }
    }

    /// `success`, `mismatch`, `damaged` or `failed`, as an episode's row names it.
    pub fn name(self) -> &'static str {
        self.into()
    }

    fn severity(self) -> u8 {
        match self {
            Outcome::Success => 0,
            Outcome::Damaged => 1,
            Outcome::Mismatch => 2,
            Outcome::Failed => 3,
        }
    }

    /// The more serious of two outcomes: failed, then mismatch, then damaged, then success.
    pub fn worst(self, other: Outcome) -> Outcome {
        if other.severity() > self.severity() {
            other
        } else {
            self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn precedence() {
        use Outcome::*;
        assert_eq!(Success.worst(Damaged), Damaged);
        assert_eq!(Damaged.worst(Mismatch), Mismatch);
        assert_eq!(Failed.worst(Mismatch), Failed);
        assert_eq!(
            [Success, Damaged, Mismatch, Failed].map(Outcome::exit_code),
            [0, 3, 1, 2]
        );
        assert_eq!(
            [Success, Damaged, Mismatch, Failed].map(Outcome::name),
            ["success", "damaged", "mismatch", "failed"]
        );
    }
}
