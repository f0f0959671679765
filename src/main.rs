//! The `tempo` command line; each command lives in its own module under `cmd/`.

mod cmd;

fn main() -> anyhow::Result<()> {
    <cmd::Cli as clap::Parser>::parse().run()
}
