//! `adp-cli`: replay and audit ADP gate decisions from MCAP robot logs.

fn main() {
    println!("adp-cli {}", env!("CARGO_PKG_VERSION"));
}
