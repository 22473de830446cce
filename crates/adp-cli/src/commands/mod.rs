//! The subcommands: each exposes `run(args) -> Result<Outcome>`.

pub mod inspect;
pub mod replay;

use adp_log::ReadOptions;
use anyhow::{Result, bail};

use crate::cli::TopicArgs;

/// A directory opens like a file on Unix and fails only when read, which the reader
/// would report as a damaged log (exit 3); it is bad input (exit 2).
pub fn refuse_directory(path: &std::path::Path, file: &std::fs::File) -> Result<()> {
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        bail!("{}: is a directory, not an MCAP log", path.display());
    }
    Ok(())
}

/// The reader's options from the topic flags.
pub fn read_options(topics: &TopicArgs) -> Result<ReadOptions> {
    let mut options = ReadOptions {
        actions_topic: topics.actions_topic.clone(),
        pose_topic: topics.pose_topic.clone(),
        decision_topic: topics.decision_topic.clone(),
        ..ReadOptions::default()
    };
    for f in &topics.field {
        let Some((role, path)) = f.split_once('=') else {
            bail!(
                "--field {f:?}: expected ROLE=PATH with ROLE actions or pose (e.g. actions=data)"
            );
        };
        let path = path.trim();
        adp_log::path::FieldPath::parse(path)?;
        match role.trim() {
            "actions" | "action" | "chunks" => options.actions_field = Some(path.to_string()),
            "pose" | "poses" => options.pose_field = Some(path.to_string()),
            other => bail!("--field {f:?}: unknown role {other:?} (expected actions or pose)"),
        }
    }
    Ok(options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_by_role() {
        let topics = TopicArgs {
            field: vec!["actions=data".into(), "pose=pose.position".into()],
            ..TopicArgs::default()
        };
        let o = read_options(&topics).unwrap();
        assert_eq!(o.actions_field.as_deref(), Some("data"));
        assert_eq!(o.pose_field.as_deref(), Some("pose.position"));
        for bad in ["data", "velocity=x", "pose=a[b"] {
            let topics = TopicArgs {
                field: vec![bad.into()],
                ..TopicArgs::default()
            };
            assert!(read_options(&topics).is_err(), "{bad}");
        }
    }
}
