#!/usr/bin/env bash
# Renders the API docs with KaTeX in headless Chromium and reports every formula that does
# not come out as written (not part of CI: it needs npm and Chromium).
#
# What it finds, page by page:
#   - KaTeX errors (`.katex-error`, with KaTeX's message);
#   - math left as raw TeX: a `$` in doc text outside code after rendering (a formula that
#     markdown split with a list item, emphasis or a paragraph break);
#   - TeX that markdown changed before KaTeX saw it: curly quotes, dashes or an ellipsis
#     from smart punctuation, and the traces of a dropped backslash (`\tanh!(`, `1.256,637`).
# tests/doc_math.rs checks the source rules in CI; this script checks the result.
#
# Needs: cargo, npm (KaTeX 0.16.9, the version of docs/katex-header.html, is installed into
# the work directory, as the CDN of the header may be out of reach), chromium
# (`apt-get install -y chromium`), python3.
# Usage: scripts/doc_math_browser.sh [WORK_DIR]   (default: a new temporary directory)
# Exit status: 0 when every formula renders, 1 otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-$(mktemp -d)}"
mkdir -p "$work"
work="$(cd "$work" && pwd)"

if [ ! -f "$work/node_modules/katex/dist/katex.min.js" ]; then
    npm install --prefix "$work" --no-audit --no-fund --silent katex@0.16.9 >/dev/null
fi
dist="$work/node_modules/katex/dist"
sed -e "s#https://cdn.jsdelivr.net/npm/katex@0.16.9/dist#file://$dist#g" \
    docs/katex-header.html >"$work/header.html"
grep -q "file://$dist/katex.min.js" "$work/header.html" || {
    echo "docs/katex-header.html does not load KaTeX 0.16.9 from the expected URL" >&2
    exit 2
}

RUSTDOCFLAGS="--html-in-header $work/header.html" \
    cargo doc --no-deps --all-features --target-dir "$work/target" --quiet

mkdir -p "$work/dom"
pages=$(cd "$work/target/doc" && find mrfluid -name '*.html' | sort)
count=0
for page in $pages; do
    out="$work/dom/${page//\//__}"
    chromium --headless --no-sandbox --disable-gpu --disable-background-networking \
        --allow-file-access-from-files --virtual-time-budget=10000 \
        --dump-dom "file://$work/target/doc/$page" >"$out" 2>/dev/null
    count=$((count + 1))
done
echo "rendered $count pages"

python3 - "$work/dom" <<'PY'
import html.parser
import pathlib
import re
import sys

SMART = "\u2018\u2019\u201c\u201d\u2013\u2014\u2026"
DROPPED = [
    (re.compile(r"\\[A-Za-z]+!"), "a command followed by `!` (was `\\!`?)"),
    (re.compile(r"\d,\d\d\d"), "digits grouped by `,` (was `\\,`?)"),
]


class Page(html.parser.HTMLParser):
    """Collects KaTeX errors, TeX annotations and the doc text outside code and math."""

    VOID = {"br", "hr", "img", "input", "link", "meta", "wbr", "source", "col", "area"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack = []  # (tag, classes)
        self.errors = []
        self.tex = []
        self.text = []
        self.formulas = 0
        self._annotation = None

    def _inside(self, pred):
        return any(pred(t, c) for t, c in self.stack)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        classes = set((a.get("class") or "").split())
        if "katex-error" in classes:
            self.errors.append(a.get("title", "?"))
        if "katex" in classes:
            self.formulas += 1
        if tag == "annotation":
            self._annotation = []
        if tag not in self.VOID:
            self.stack.append((tag, classes))

    def handle_endtag(self, tag):
        if tag == "annotation" and self._annotation is not None:
            self.tex.append("".join(self._annotation))
            self._annotation = None
        while self.stack:
            t, _ = self.stack.pop()
            if t == tag:
                break

    def handle_data(self, data):
        if self._annotation is not None:
            self._annotation.append(data)
            return
        in_doc = self._inside(lambda t, c: "docblock" in c or "docblock-short" in c)
        hidden = self._inside(
            lambda t, c: t in ("code", "pre", "script", "style")
            or "katex" in c
            or "katex-error" in c
        )
        if in_doc and not hidden:
            self.text.append(data)


problems = 0
formulas = 0
for dom in sorted(pathlib.Path(sys.argv[1]).iterdir()):
    p = Page()
    p.feed(dom.read_text(errors="replace"))
    formulas += p.formulas
    name = dom.name.replace("__", "/")
    for e in p.errors:
        print(f"{name}: KaTeX error: {e}")
        problems += 1
    for chunk in p.text:
        if "$" in chunk:
            print(f"{name}: raw TeX left in the text: {chunk.strip()[:100]!r}")
            problems += 1
    for tex in p.tex:
        bad = [ch for ch in SMART if ch in tex]
        if bad:
            print(f"{name}: smart punctuation {''.join(bad)!r} in {tex[:100]!r}")
            problems += 1
        for pat, why in DROPPED:
            if pat.search(tex):
                print(f"{name}: {why} in {tex[:100]!r}")
                problems += 1
print(f"{formulas} formulas rendered, {problems} problems")
sys.exit(1 if problems else 0)
PY
