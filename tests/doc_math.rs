//! The TeX in the doc comments survives markdown: KaTeX (docs/katex-header.html) renders
//! the text that rustdoc's markdown leaves, so every `$...$` and `$$...$$` span of a `///`
//! or `//!` comment in `src/` (and of `README.md`, which is the crate's front page) must
//! come out of markdown unchanged. The rules are those of docs/design.md, "Writing math in
//! doc comments"; this test fails with `file:line` for each span that breaks one:
//!
//! - a backslash before ASCII punctuation that markdown eats: `\,` `\;` `\!` `\{` `\|` ...
//!   (write `\\,`; `\_` and `\*` are the markdown escapes of the emphasis characters and
//!   allowed), and a TeX line break `\\` written as two backslashes (write `\\\\`);
//! - smart punctuation: a `'` (becomes a curly apostrophe: write `^\prime`), a `"`, `--`
//!   or `...` (write `\dots`);
//! - a line inside a formula that markdown starts a block with: a list item (`-`, `+`,
//!   `*`, `1.`, and any line starting with `-`, `+` or `*`), a quote (`>`), a heading
//!   (`#`), a setext underline (`===`), or a blank line;
//! - an `_` or `*` that can open emphasis (CommonMark's flanking rules) with a later one
//!   in the same paragraph that can close it, where either is inside math (write `\_`).
//!
//! The self-tests at the end feed deliberately broken strings through the same checks.

use std::fs;
use std::path::{Path, PathBuf};

/// One problem found: where, and what.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Finding {
    line: usize,
    message: String,
}

/// The doc-comment blocks of a Rust source: (first line number, text), one block per run of
/// consecutive `///` or `//!` lines, each line without its marker and one following space.
fn doc_blocks(source: &str) -> Vec<(usize, String)> {
    let mut blocks = Vec::new();
    let mut current: Option<(usize, String, &'static str)> = None;
    for (i, line) in source.lines().enumerate() {
        let trimmed = line.trim_start();
        let kind = if trimmed.starts_with("//!") {
            Some("//!")
        } else if trimmed.starts_with("///") && !trimmed.starts_with("////") {
            Some("///")
        } else {
            None
        };
        match kind {
            Some(k) => {
                let body = &trimmed[3..];
                let body = body.strip_prefix(' ').unwrap_or(body);
                match &mut current {
                    Some((_, text, ck)) if *ck == k => {
                        text.push('\n');
                        text.push_str(body);
                    }
                    _ => {
                        if let Some((l, t, _)) = current.take() {
                            blocks.push((l, t));
                        }
                        current = Some((i + 1, body.to_string(), k));
                    }
                }
            }
            None => {
                if let Some((l, t, _)) = current.take() {
                    blocks.push((l, t));
                }
            }
        }
    }
    if let Some((l, t, _)) = current {
        blocks.push((l, t));
    }
    blocks
}

/// `text` with fenced code blocks and inline code spans replaced by spaces (newlines kept),
/// so that only prose and math remain at their original offsets.
fn blank_code(text: &str) -> Vec<char> {
    let mut out: Vec<char> = Vec::with_capacity(text.len());
    let mut fence: Option<String> = None;
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        let marker: String = t.chars().take_while(|&c| c == '`' || c == '~').collect();
        let is_fence = marker.len() >= 3
            && marker
                .chars()
                .all(|c| c == marker.chars().next().unwrap_or('`'));
        let blank = |out: &mut Vec<char>| {
            out.extend(line.chars().map(|c| if c == '\n' { '\n' } else { ' ' }));
        };
        match &fence {
            Some(f) => {
                blank(&mut out);
                if is_fence && marker.starts_with(f.as_str()) {
                    fence = None;
                }
            }
            None if is_fence => {
                blank(&mut out);
                fence = Some(marker);
            }
            None => out.extend(line.chars()),
        }
    }
    // Inline code: a run of backticks up to the next run of the same length.
    let mut i = 0;
    while i < out.len() {
        if out[i] != '`' {
            i += 1;
            continue;
        }
        let run = out[i..].iter().take_while(|&&c| c == '`').count();
        let mut j = i + run;
        let mut close = None;
        while j < out.len() {
            if out[j] == '`' {
                let r = out[j..].iter().take_while(|&&c| c == '`').count();
                if r == run {
                    close = Some(j);
                    break;
                }
                j += r;
            } else {
                j += 1;
            }
        }
        match close {
            Some(j) => {
                for c in &mut out[i..j + run] {
                    if *c != '\n' {
                        *c = ' ';
                    }
                }
                i = j + run;
            }
            None => i += run,
        }
    }
    out
}

/// Math spans of `chars` as (start, end, display): the contents between the delimiters,
/// found as KaTeX's auto-render does (`$$` first, then `$`).
fn math_spans(chars: &[char]) -> Vec<(usize, usize, bool)> {
    let mut spans = Vec::new();
    let mut i = 0;
    let escaped = |k: usize| k > 0 && chars[k - 1] == '\\';
    while i < chars.len() {
        if chars[i] != '$' || escaped(i) {
            i += 1;
            continue;
        }
        let display = chars.get(i + 1) == Some(&'$');
        let open = if display { i + 2 } else { i + 1 };
        let mut j = open;
        let mut end = None;
        while j < chars.len() {
            if chars[j] == '$' && !escaped(j) {
                if !display {
                    end = Some(j);
                    break;
                }
                if chars.get(j + 1) == Some(&'$') {
                    end = Some(j);
                    break;
                }
            }
            j += 1;
        }
        match end {
            Some(j) => {
                spans.push((open, j, display));
                i = j + if display { 2 } else { 1 };
            }
            None => break,
        }
    }
    spans
}

fn is_ascii_punct(c: char) -> bool {
    c.is_ascii_punctuation()
}

/// CommonMark's punctuation (ASCII or Unicode punctuation and symbols, approximately).
fn is_punct(c: char) -> bool {
    c.is_ascii_punctuation() || (!c.is_alphanumeric() && !c.is_whitespace() && !c.is_control())
}

/// Whether the delimiter run `chars[start..end]` (of `_` or `*`) can open / close emphasis.
fn flanking(chars: &[char], start: usize, end: usize) -> (bool, bool) {
    let before = if start == 0 { ' ' } else { chars[start - 1] };
    let after = chars.get(end).copied().unwrap_or(' ');
    let ws = |c: char| c.is_whitespace();
    let left = !ws(after) && (!is_punct(after) || ws(before) || is_punct(before));
    let right = !ws(before) && (!is_punct(before) || ws(after) || is_punct(after));
    if chars[start] == '*' {
        (left, right)
    } else {
        (
            left && (!right || is_punct(before)),
            right && (!left || is_punct(after)),
        )
    }
}

/// All problems in one markdown text (a doc block, or README.md); `first_line` is the
/// line number of its first line.
fn check_text(text: &str, first_line: usize) -> Vec<Finding> {
    let chars = blank_code(text);
    let line_of = |k: usize| first_line + chars[..k].iter().filter(|&&c| c == '\n').count();
    let spans = math_spans(&chars);
    let in_math = |k: usize| spans.iter().any(|&(a, b, _)| k >= a && k < b);
    let mut found = Vec::new();
    let mut push = |k: usize, message: String| {
        found.push(Finding {
            line: line_of(k),
            message,
        });
    };

    for &(a, b, display) in &spans {
        let math: String = chars[a..b].iter().collect();
        let show = if math.chars().count() > 60 {
            format!("{}...", math.chars().take(57).collect::<String>())
        } else {
            math.clone()
        };
        let show = show.replace('\n', " ");
        // Backslashes: markdown turns `\\` into `\` and `\<punct>` into `<punct>`; one
        // finding per formula and character.
        let mut seen: Vec<char> = Vec::new();
        let mut k = a;
        while k < b {
            if chars[k] != '\\' {
                k += 1;
                continue;
            }
            let run = chars[k..b].iter().take_while(|&&c| c == '\\').count();
            let next = chars.get(k + run).copied().filter(|_| k + run < b);
            match next {
                Some(c)
                    if run % 2 == 1
                        && is_ascii_punct(c)
                        && c != '_'
                        && c != '*'
                        && !seen.contains(&c) =>
                {
                    seen.push(c);
                    push(
                        k,
                        format!(
                            "`\\{c}` in `{show}`: markdown drops the backslash; write `\\\\{c}`"
                        ),
                    );
                }
                Some(c) if run == 2 && c.is_whitespace() => push(
                    k,
                    format!(
                        "`\\\\` in `{show}`: markdown makes it one backslash; write `\\\\\\\\`"
                    ),
                ),
                None if run == 2 => push(
                    k,
                    format!(
                        "`\\\\` in `{show}`: markdown makes it one backslash; write `\\\\\\\\`"
                    ),
                ),
                _ => {}
            }
            k += run + 1;
        }
        // Smart punctuation.
        for (pat, fix) in [
            ("'", "write `^\\prime` (`f^{\\prime\\prime}` for f'')"),
            ("\"", "write `\\text{...}` without quotes"),
            (
                "--",
                "markdown makes a dash of it; put a space or braces between",
            ),
            ("...", "markdown makes an ellipsis of it; write `\\dots`"),
        ] {
            if let Some(off) = math.find(pat) {
                let k = a + math[..off].chars().count();
                push(
                    k,
                    format!("`{pat}` in `{show}`: smart punctuation changes it; {fix}"),
                );
            }
        }
        // Lines inside a formula that start a markdown block.
        let mut offset = a;
        for (n, line) in math.split('\n').enumerate() {
            let start = offset;
            offset += line.chars().count() + 1;
            if n == 0 {
                continue;
            }
            let t = line.trim_start();
            let digits = t.chars().take_while(char::is_ascii_digit).count();
            let ordered = digits > 0
                && matches!(t[digits..].chars().next(), Some('.' | ')'))
                && t[digits + 1..]
                    .chars()
                    .next()
                    .is_none_or(char::is_whitespace);
            let bad = if t.is_empty() {
                Some("a blank line ends the paragraph")
            } else if t.starts_with(['-', '+', '*']) {
                Some("a line starting with `-`, `+` or `*` can become a list item or a rule")
            } else if ordered {
                Some("a line starting with `1.` or `1)` becomes a numbered list item")
            } else if t.starts_with('>') {
                Some("a line starting with `>` becomes a quote")
            } else if t.starts_with('#') {
                Some("a line starting with `#` can become a heading")
            } else if t.trim_end().chars().all(|c| c == '=') {
                Some("a line starting with `=` can underline the text above into a heading")
            } else {
                None
            };
            if let Some(why) = bad {
                let kind = if display {
                    "display formula"
                } else {
                    "formula"
                };
                push(
                    start,
                    format!("{kind} `{show}`: {why}; end the line before with the operator"),
                );
            }
        }
    }

    // Emphasis: per paragraph, an opener with a later closer of the same character.
    let mut para_start = 0;
    let mut k = 0;
    let mut bounds = Vec::new();
    while k <= chars.len() {
        // A paragraph ends at a blank line and before a line that starts a list item, a
        // heading or a quote.
        let blank_line = k == chars.len()
            || (chars[k] == '\n' && k + 1 < chars.len() && {
                let next: String = chars[k + 1..].iter().take_while(|&&c| c != '\n').collect();
                let t = next.trim_start();
                let digits = t.chars().take_while(char::is_ascii_digit).count();
                t.is_empty()
                    || t.starts_with("- ")
                    || t.starts_with("* ")
                    || t.starts_with("+ ")
                    || t.starts_with('#')
                    || t.starts_with('>')
                    || (digits > 0
                        && (t[digits..].starts_with(". ") || t[digits..].starts_with(") ")))
            });
        if blank_line {
            bounds.push((para_start, k));
            para_start = k + 1;
        }
        k += 1;
    }
    for (p0, p1) in bounds {
        for delim in ['_', '*'] {
            let mut runs = Vec::new();
            let mut k = p0;
            while k < p1 {
                if chars[k] == delim {
                    let backslashes = chars[..k].iter().rev().take_while(|&&c| c == '\\').count();
                    let run = chars[k..p1].iter().take_while(|&&c| c == delim).count();
                    if backslashes % 2 == 0 {
                        let (open, close) = flanking(&chars, k, k + run);
                        runs.push((k, open, close));
                    }
                    k += run;
                } else {
                    k += 1;
                }
            }
            for (i, &(o, open, _)) in runs.iter().enumerate() {
                if !open {
                    continue;
                }
                if let Some(&(c, _, _)) = runs[i + 1..].iter().find(|r| r.2) {
                    if in_math(o) || in_math(c) {
                        let near: String = chars[o.saturating_sub(12)..(o + 12).min(chars.len())]
                            .iter()
                            .collect::<String>()
                            .replace('\n', " ");
                        push(
                            o,
                            format!(
                                "`{delim}` near `{near}` can open emphasis that a `{delim}` on line {} closes; write `\\{delim}`",
                                line_of(c)
                            ),
                        );
                        break;
                    }
                }
            }
        }
    }
    found.sort_by_key(|f| f.line);
    found
}

/// All problems of a Rust source file.
fn check_rust(source: &str) -> Vec<Finding> {
    doc_blocks(source)
        .into_iter()
        .flat_map(|(line, text)| check_text(&text, line))
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn doc_comment_math_survives_markdown() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    assert!(files.len() > 10, "found only {} source files", files.len());
    let mut report = Vec::new();
    let mut spans = 0;
    for f in &files {
        let src = fs::read_to_string(f).unwrap();
        for (_, text) in doc_blocks(&src) {
            spans += math_spans(&blank_code(&text)).len();
        }
        for finding in check_rust(&src) {
            let rel = f.strip_prefix(root).unwrap_or(f);
            report.push(format!(
                "{}:{}: {}",
                rel.display(),
                finding.line,
                finding.message
            ));
        }
    }
    let readme = fs::read_to_string(root.join("README.md")).unwrap();
    for finding in check_text(&readme, 1) {
        report.push(format!("README.md:{}: {}", finding.line, finding.message));
    }
    assert!(
        spans > 100,
        "found only {spans} math spans in src/: is the scan broken?"
    );
    assert!(
        report.is_empty(),
        "{} doc-comment formulas break in markdown (see docs/design.md, \"Writing math in doc comments\"):\n{}",
        report.len(),
        report.join("\n")
    );
}

/// The messages found in a `///` block made of `lines`.
fn findings(lines: &str) -> Vec<String> {
    let src: String = lines.lines().map(|l| format!("/// {l}\n")).collect();
    check_rust(&src).into_iter().map(|f| f.message).collect()
}

#[test]
fn self_test_catches_each_broken_pattern() {
    let cases: &[(&str, &str)] = &[
        // Thin, medium and negative spaces, braces and norms lose the backslash.
        (r"A thin space $a\,b$.", r"`\,`"),
        (r"A medium space $a\;b$.", r"`\;`"),
        (r"A negative space $\tanh\!(x)$.", r"`\!`"),
        (r"A set $\{x\}$.", r"`\{`"),
        (r"A norm $\|x\|$.", r"`\|`"),
        (r"A display $$a \\ b$$ with a line break.", r"`\\`"),
        // Smart punctuation.
        (r"A prime $M'(H)$.", "`'`"),
        (r#"Quotes $\text{"a"}$."#, "`\"`"),
        (r"Dots $1, 2, ..., n$.", "`...`"),
        // Display formulas with lines that start markdown blocks.
        ("A display\n$$a = b\n- c$$", "list item"),
        ("A display\n$$a = b\n+ c$$", "list item"),
        ("A display\n$$a = b\n* c$$", "list item"),
        ("A display\n$$a = b\n1. c$$", "numbered list"),
        ("A display\n$$a = b\n\nc$$", "blank line"),
        ("A display\n$$a + b\n==$$", "heading"),
        // Emphasis from underscores and stars.
        (
            r"The map $G(x)_i = V_i \mathbf M_i(\mathbf B_\mathrm{applied} + [T x]_i)$.",
            "emphasis",
        ),
        (r"Two $\mathbf{r}_{ij}$ and $\mathbf{m}_{j}$.", "emphasis"),
        (r"Stars $a *b* c$.", "emphasis"),
        // Across math and prose in one paragraph.
        (r"Prose _start and $x_\mathrm{a}$ end.", "emphasis"),
    ];
    for (text, expect) in cases {
        let got = findings(text);
        assert!(
            got.iter().any(|m| m.contains(expect)),
            "{text:?}: expected a finding containing {expect:?}, got {got:?}"
        );
    }
    // Line numbers point at the formula's line.
    let src = "//! Title\n//!\n//! See $a\\,b$.\nfn f() {}\n";
    let got = check_rust(src);
    assert_eq!(got.len(), 1, "{got:?}");
    assert_eq!(got[0].line, 3);
}

#[test]
fn self_test_passes_clean_math() {
    let clean = [
        r"A thin space $a\\,b$, a medium one $a\\;b$, a negative one $\tanh\\!(x)$.",
        r"A set $\\{x\\}$ and a norm $\\|x\\|$ and a line break $$a \\\\ b$$.",
        r"Primes $M^\prime(H)$, $F^{\prime\prime}$.",
        r"Subscripts $\chi_\mathrm{MRF}/(1 - \chi_\mathrm{MRF}/3)$ and $x_i + y_j$.",
        r"Escaped $G(x)\_i = x_i - f(x)\_i$ and $\mathbf{r}\_{ij}$, $\mathbf{m}\_{j}$.",
        "A display\n$$a = b -\n c + d$$\ncontinued.",
        r"Code is skipped: `a\,b $x'$` and ```$y_1$``` are not math.",
        "Prose *emphasis* and _emphasis_ outside math, and $x_1$.",
        r"Ranges $[0, 1]$, a product $a \cdot b$, a star $\mathbf{m}^*$.",
        "```\nlet s = \"$a\\,b$\";\n```",
    ];
    for text in clean {
        let got = findings(text);
        assert!(got.is_empty(), "{text:?}: unexpected findings {got:?}");
    }
}
