//! `recall cli-reference`: every command's `--help` as Markdown, the text of docs/cli.md
//! (a test checks that file against it, so the reference cannot drift from the code).

use clap::CommandFactory;

use crate::cli::Cli;

/// Help is wrapped at this width, whatever the terminal.
const WIDTH: usize = 100;

pub fn markdown() -> String {
    let mut command = Cli::command().term_width(WIDTH);
    command.build();
    let mut out = String::from(
        "# Command-line reference\n\nEvery command's `--help`. Regenerate this file with \
         `cargo run --release -- cli-reference > docs/cli.md`; a test fails when it differs.\n",
    );
    section(&mut out, &command, "recall");
    out
}

fn section(out: &mut String, command: &clap::Command, path: &str) {
    let help = command.clone().term_width(WIDTH).render_long_help().to_string();
    out.push_str(&format!("\n## `{path}`\n\n```text\n{}\n```\n", help.trim_end()));
    for sub in command.get_subcommands().filter(|sub| !sub.is_hide_set() && sub.get_name() != "help") {
        section(out, sub, &format!("{path} {}", sub.get_name()));
    }
}
