//! What `adp-cli replay` says about a file on stderr: where damaged data ended, the
//! messages that could not be decoded (by channel and cause), the reader's notes.

use adp_replay::{FileReport, Integrity};

use crate::render::text::escape;

/// Diagnostics of one file, one line each (`warning: …`, `note: …`), names and causes
/// from the log escaped ([`escape`]).
pub fn diagnostics(label: &str, report: &FileReport) -> String {
    let label = escape(label);
    let mut s = String::new();
    match &report.integrity {
        Integrity::Intact => {}
        Integrity::DataIntact(why) => s.push_str(&format!(
            "warning: {label}: every message was read, but {why}\n"
        )),
        Integrity::Damaged(why) => s.push_str(&format!(
            "warning: {label}: damaged, replayed what was intact: {why}\n"
        )),
    }
    for u in &report.read.undecodable {
        let what = match u.role {
            adp_log::Role::Actions if report.poses_only.is_none() => {
                ", each replayed as an invalid_input window"
            }
            _ => "",
        };
        s.push_str(&format!(
            "warning: {label}: {} message(s) on {} ({}) could not be decoded{what}, the first \
             at log time {} ns: {}\n",
            u.count,
            escape(&u.topic),
            u.role,
            u.first_log_time,
            escape(&adp_core::error::brief(&u.cause))
        ));
    }
    for n in &report.read.notes {
        s.push_str(&format!("note: {label}: {}\n", escape(n)));
    }
    if report.read.out_of_order > 0 {
        s.push_str(&format!(
            "note: {label}: {} events came out of log-time order\n",
            report.read.out_of_order
        ));
    }
    s
}
