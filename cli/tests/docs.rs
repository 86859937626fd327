//! The documentation's commands, run: the README, `docs/tools.md` and the pages of `docs/cli/`
//! as CLI snapshot tests with `trycmd`, and every other `capture …` line of the README and of
//! every page at the top of `docs/` ([`pages`]) parsed by the real argument parser.
//!
//! - Every ```` ```console ```` block of `README.md`, `docs/tools.md` and `docs/cli/*.md` is a session: each
//!   `$ capture …` line runs the debug binary from the repository root, and what it prints
//!   (stdout and stderr) must match the lines below it; `? failed` marks a command that must
//!   fail. `[..]` stands for the rest of a line and `...` for whole lines, where the output
//!   varies (times, paths, rates). After a deliberate change, `TRYCMD=overwrite cargo test -p
//!   capture --test docs` rewrites the outputs in the pages (review the diff).
//! - The pages' ```` ```bash ```` blocks hold what cannot run in a test (servers, training,
//!   Docker). Each of their lines that starts with `capture` and names no placeholder runs with
//!   `--help` appended: the parser reads every flag and value before it prints the help, so a
//!   renamed flag or a value it no longer takes fails the test.

use std::path::{Path, PathBuf};

fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("cli/ has a parent")
        .to_path_buf()
}

#[test]
fn the_readme_and_docs_cli_console_blocks_print_what_they_show() {
    let root = repository();
    // The pages' paths (fixtures, data) are relative to the repository root, as a reader
    // types them after `cd` into a clone. No other test in this file depends on the cwd.
    std::env::set_current_dir(&root).expect("cd to the repository root");
    trycmd::TestCases::new()
        .register_bin("capture", trycmd::cargo::cargo_bin!("capture"))
        // Log lines carry timestamps; the pages show what the commands print.
        .env("RUST_LOG", "error")
        .env("NO_COLOR", "1")
        .case(root.join("README.md"))
        .case(root.join("docs/tools.md"))
        .case(root.join("docs/cli/*.md"));
}

/// The pages whose ```` ```bash ```` blocks' `capture` lines must parse: the README and every
/// page at the top of `docs/` (the ones the README links to, and `docs/RESULTS.md`).
fn pages() -> Vec<PathBuf> {
    let root = repository();
    let mut pages = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .map(|entry| entry.expect("docs/ entry").path())
        .filter(|path| path.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

/// The `capture …` command lines of the ```` ```bash ```` blocks of `markdown`, with `\`
/// continuations joined, comments dropped and optional parts (`[--json]`) taken as given,
/// leaving out lines with placeholders (`|`, `<`, `...`, capitals such as `FILE`).
fn bash_block_commands(markdown: &str) -> Vec<String> {
    let mut commands = Vec::new();
    let mut in_bash = false;
    let mut pending = String::new();
    for line in markdown.lines() {
        let trimmed = line.trim();
        if let Some(info) = trimmed.strip_prefix("```") {
            in_bash = !in_bash && info.trim() == "bash";
            pending.clear();
            continue;
        }
        if !in_bash {
            continue;
        }
        let code = match trimmed.find(" #") {
            Some(at) => trimmed[..at].trim_end(),
            None if trimmed.starts_with('#') => "",
            None => trimmed,
        };
        if let Some(head) = code.strip_suffix('\\') {
            pending.push_str(head);
            pending.push(' ');
            continue;
        }
        pending.push_str(code);
        let command = std::mem::take(&mut pending);
        let command = command.split_whitespace().collect::<Vec<_>>().join(" ");
        // An optional part without alternatives (`[--json]`, `[--weights FILE]`) is checked
        // as if given.
        let command = command.replace(['[', ']'], "");
        let placeholder = command.contains(['|', '<'])
            || command.contains("...")
            || command.split_whitespace().any(|word| {
                let mut letters = word.chars().filter(char::is_ascii_alphabetic).peekable();
                letters.peek().is_some() && letters.all(|c| c.is_ascii_uppercase())
            });
        if command.starts_with("capture ") && !placeholder {
            commands.push(command);
        }
    }
    commands
}

#[test]
fn every_capture_line_of_the_pages_bash_blocks_parses() {
    let mut commands = Vec::new();
    let pages = pages();
    assert!(pages.len() >= 9, "{pages:?}");
    for page in &pages {
        let text = std::fs::read_to_string(page).expect("a page");
        commands.extend(bash_block_commands(&text));
    }
    assert!(
        commands.len() >= 10,
        "expected the pages' role, evaluation and tool commands, found {commands:?}"
    );
    for command in &commands {
        eprintln!("parsing `{command} --help`");
        let words: Vec<&str> = command.split_whitespace().skip(1).collect();
        snapbox::cmd::Command::new(snapbox::cmd::cargo_bin!("capture"))
            .args(&words)
            .arg("--help")
            .env("RUST_LOG", "error")
            .assert()
            .success();
    }
}

#[test]
fn placeholders_and_continuations_are_handled() {
    let markdown = "```bash\ncapture a --x 1 \\\n  --y 2   # note\ncapture b FILE\n\
                    capture e RUN_DIR\ncapture c [--json]\ncapture f [--g h | --i]\n\
                    docker run capture\n```\n```console\n$ capture d\n```\n";
    assert_eq!(
        bash_block_commands(markdown),
        ["capture a --x 1 --y 2", "capture c --json"]
    );
}

/// The relative links of `markdown` (`](target)`, without a scheme), anchors dropped.
fn relative_links(markdown: &str) -> Vec<String> {
    let mut links = Vec::new();
    let mut rest = markdown;
    while let Some(start) = rest.find("](") {
        rest = &rest[start + 2..];
        let Some(end) = rest.find(')') else { break };
        let target = rest[..end].split('#').next().unwrap_or_default().trim();
        if !target.is_empty() && !target.contains("://") && !target.starts_with("mailto:") {
            links.push(target.to_string());
        }
        rest = &rest[end..];
    }
    links
}

#[test]
fn every_relative_link_of_the_pages_names_a_file_that_exists() {
    let mut checked = 0;
    for page in pages() {
        let text = std::fs::read_to_string(&page).expect("a page");
        let dir = page.parent().expect("a page's folder");
        for link in relative_links(&text) {
            assert!(
                dir.join(&link).exists(),
                "{}: the link {link} names no file",
                page.display()
            );
            checked += 1;
        }
    }
    assert!(
        checked >= 20,
        "expected the pages' links, checked {checked}"
    );
}
