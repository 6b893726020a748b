#!/usr/bin/env python3
"""Checks that what the documentation names exists (ctest `docs_check`).

    scripts/check_docs.py [--root CHECKOUT] [--cli build/codetalker]

For README.md, docs/*.md and models/README.md:
  - every repository path it names (`src/io/audio.cpp`, docs/EXPORT.md, a Markdown link,
    brace forms such as `vocaset_stage{1,2}` and globs included) is a file or folder of the
    checkout: a path counts as the repository's when its first component is a top-level
    entry of the checkout (src/, docs/, config/, ...) or it is a Markdown link target;
    paths the build or a run writes (git-ignored, e.g. build/, data/) are not checked;
  - it cites nothing outside the repository: "SPEC §N" and SPEC.md are ../shared/SPEC.md,
    which a user of the repository does not have;
  - every section it points at exists: a link's #anchor is a heading of that document, and
    a quoted "Title" followed by below/above is a heading of the same document;
  - with --cli: every `codetalker CMD ...` line (inline code or a code block) names a
    subcommand, and each --flag on it is in `codetalker CMD --help`; a flag quoted on its own
    (`--quick`) exists in some command's --help, and a default stated for it ("`--port`
    (default 8080)") is the one its --help shows.
For the sources (include/, src/, apps/, python/, tests/, scripts/, web/ *.h *.cpp *.py *.mjs *.js
*.sh, CMake files; or those given with --source): their comments cite nothing outside the
repository (SPEC as above) and every docs/*.md they name exists.
Exit status 1 with one line per finding (FILE:LINE: what), 0 when clean.
"""

import argparse
import concurrent.futures
import glob
import os
import re
import shlex
import subprocess
import sys

DOCS = ["README.md", "models/README.md"]  # + docs/*.md
SOURCE_DIRS = ["include", "src", "apps", "python", "tests", "scripts", "web", "cmake", "examples"]
SOURCE_EXT = (".h", ".hpp", ".cpp", ".c", ".py", ".pyi", ".mjs", ".js", ".sh", ".cmake", "CMakeLists.txt")
SOURCE_SKIP = ("node_modules", "tests/docs/", "scripts/check_docs.py")  # fixtures, the patterns themselves
DOC_PATH_RE = re.compile(r"(?<![\w./-])docs/[A-Za-z0-9_]+\.md\b")

# A path-like word: letters, digits, _ . - / { } , * (brace and glob forms).
PATH_RE = re.compile(r"(?<![\w./{}-])((?:\.\./|\./)?[A-Za-z0-9_.{},*-]+(?:/[A-Za-z0-9_.{},*-]*)+|[A-Za-z0-9_-]+\.md)")
LINK_RE = re.compile(r"\]\(([^)\s]+)\)")
CODE_SPAN_RE = re.compile(r"`([^`\n]+)`")
SPEC_RE = re.compile(r"\bSPEC\s*§|\bSPEC\.md\b|shared/SPEC")
QUOTED_SECTION_RE = re.compile(r"[\"“]([^\"”\n]{2,60})[\"”]\s*\(?(?:below|above)\b")
FLAG_RE = re.compile(r"(?<![\w-])--[a-z0-9][a-z0-9-]*")
# "`--flag [ARG]` (default X)" in a doc; "  --flag TYPE...=X" in CLI11's --help.
DOC_DEFAULT_RE = re.compile(r"`(--[a-z0-9][a-z0-9-]*)(?: [^`]*)?`\s*\(default ([^),;\s]+)")
HELP_OPTION_RE = re.compile(r"^\s+(?:-\w,)?(--[a-z0-9][a-z0-9-]*)((?: \S+)*)", re.M)  # up to the description
GLOBAL_FLAGS = {"--help", "--version"}
# Options of other programs the docs quote on their own (torchrun's, in DISTRIBUTED.md; pip's and
# venv's, in README.md's Python section).
FOREIGN_FLAGS = {"--redirects", "--max-restarts", "--nproc-per-node", "--nnodes", "--node-rank", "--master-addr",
                 "--master-port", "--no-python", "--no-build-isolation", "--system-site-packages"}


def slug(heading):
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def headings(text):
    out, fenced = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced:
            m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
            if m:
                out.append(m.group(1))
    return out


def expand_braces(p):
    m = re.search(r"\{([^{}]*)\}", p)
    if not m:
        return [p]
    out = []
    for alt in m.group(1).split(","):
        out += expand_braces(p[: m.start()] + alt + p[m.end():])
    return out


class Checker:
    def __init__(self, root, cli):
        self.root = root
        self.cli = cli
        self.findings = []
        self.top = set(os.listdir(root)) - {".git", "build"}
        self.ignored_cache = {}
        self.help_cache = {}
        self.commands = self._commands() if cli else None
        self.all_flags = None

    def find(self, doc, line, what):
        self.findings.append(f"{doc}:{line}: {what}")

    # ---- files
    def ignored(self, rel):
        if rel not in self.ignored_cache:
            r = subprocess.run(["git", "-C", self.root, "check-ignore", "-q", "--no-index", rel],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            r2 = subprocess.run(["git", "-C", self.root, "check-ignore", "-q", "--no-index", rel + "/x"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            self.ignored_cache[rel] = r.returncode == 0 or r2.returncode == 0  # a file, or a folder's content
        return self.ignored_cache[rel]

    def exists(self, path):
        full = os.path.join(self.root, path)
        return bool(glob.glob(full)) if "*" in path else os.path.exists(full)

    def module_exists(self, path):
        """A module-relative name, as the docs write them: models/load.h is
        include/codetalker/models/load.h, src/serve/http_util is http_util.{h,cpp}."""
        for base in ("", "src/", "include/codetalker/"):
            for ext in ("", ".h", ".cpp"):
                if self.exists(base + path + ext):
                    return True
        return False

    def check_path(self, doc, n, word, base_dir, link=False):
        word = word.rstrip(".,;:")
        if not word or "://" in word or word.startswith("#") or word.startswith("mailto:"):
            return
        word = word.split("#")[0]
        if not word:
            return
        if link:
            rel = os.path.normpath(os.path.join(base_dir, word))
        else:
            if word.startswith("../") or word.startswith("/"):
                return  # outside the checkout (../shared, system paths): not the repository's
            rel = os.path.normpath(word[2:] if word.startswith("./") else word)
            first = rel.split("/")[0]
            if first not in self.top or first == rel and not rel.endswith(".md"):
                if not (rel.endswith(".md") and "/" not in rel):
                    return
            if "/" not in rel:  # a bare NAME.md: in the doc's folder, else at the top
                cands = [os.path.normpath(os.path.join(base_dir, rel)), rel]
                if not any(self.exists(c) for c in cands):
                    self.find(doc, n, f"names {word}, which is not in the repository")
                return
        if rel.startswith(".."):
            return
        for p in expand_braces(rel):
            if self.ignored(p.replace("*", "x")):
                continue  # written by the build or a run
            if not self.exists(p) and (link or not self.module_exists(p)):
                self.find(doc, n, f"names {word}, which is not in the repository")
                return

    # ---- CLI
    def help(self, words):
        key = tuple(words)
        if key not in self.help_cache:
            r = subprocess.run([self.cli] + list(words) + ["--help"], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, timeout=60)
            self.help_cache[key] = r.stdout if r.returncode == 0 else None
        return self.help_cache[key]

    @staticmethod
    def subcommands(help_text):
        out, inside = set(), False
        for line in (help_text or "").splitlines():
            if re.match(r"^subcommands?:", line.strip(), re.I):
                inside = True
                continue
            if inside:
                m = re.match(r"^\s+([a-z][a-z0-9-]*)\b", line)
                if m:
                    out.add(m.group(1))
                elif line.strip() and not line.startswith(" "):
                    inside = False
        return out

    def _commands(self):
        commands = self.subcommands(self.help([]))
        # Every command's --help at once (each is a process start): seconds, not tens of them.
        with concurrent.futures.ThreadPoolExecutor(max_workers=8) as pool:
            list(pool.map(lambda c: self.help([c]), sorted(commands)))
            nested = [[c, s] for c in sorted(commands) for s in sorted(self.subcommands(self.help([c])))]
            list(pool.map(self.help, nested))
        return commands

    def flags_of(self, words):
        h = self.help(words)
        return set(FLAG_RE.findall(h)) if h is not None else None

    def global_flags(self):
        return self.flags_of([]) | GLOBAL_FLAGS

    def every_help(self):
        for c in sorted(self.commands):
            yield self.help([c]) or ""
            for s in sorted(self.subcommands(self.help([c]))):
                yield self.help([c, s]) or ""

    def every_flag(self):
        if self.all_flags is None:
            flags = set(self.global_flags())
            for h in self.every_help():
                flags |= set(FLAG_RE.findall(h))
            self.all_flags = flags
        return self.all_flags

    def defaults_of(self, flag):
        """The defaults the commands' --help show for `flag` (several commands may have it)."""
        return {sig.rsplit("=", 1)[1] for h in self.every_help() for f, sig in HELP_OPTION_RE.findall(h)
                if f == flag and "=" in sig}

    def check_default(self, doc, n, flag, stated):
        shown = self.defaults_of(flag)
        if not shown:
            return

        def same(a, b):
            try:
                return float(a) == float(b)
            except ValueError:
                return a.strip("`'\"") == b.strip("`'\"")

        if not any(same(stated, d) for d in shown):
            self.find(doc, n, f"`{flag}` (default {stated}): --help shows the default {', '.join(sorted(shown))}")

    def check_command(self, doc, n, line):
        m = re.search(r"(?:^|[\s;&|(`$])(?:\S*/)?codetalker((?:\s+[^\s#]+)*)", line)
        if not m:
            return
        try:
            words = shlex.split(m.group(1), comments=True)
        except ValueError:
            words = m.group(1).split()
        words = [w for w in words if w not in ("\\",)]
        # Global options before the subcommand.
        i, gflags = 0, self.global_flags()
        while i < len(words) and words[i].startswith("-"):
            if words[i].split("=")[0] not in gflags | {"-q"}:
                self.find(doc, n, f"`codetalker {words[i]}`: no such global option (codetalker --help)")
            i += 2 if words[i] == "--threads" else 1
        if i >= len(words):
            return
        cmd = words[i]
        if not re.match(r"^[a-z][a-z0-9-]*$", cmd):
            return  # prose such as "codetalker's", a placeholder
        if cmd not in self.commands:
            self.find(doc, n, f"`codetalker {cmd}`: no such command (codetalker --help lists them)")
            return
        path = [cmd]
        subs = self.subcommands(self.help(path))
        if subs and i + 1 < len(words) and words[i + 1] in subs:
            path.append(words[i + 1])
            i += 1
        flags = (self.flags_of(path) or set()) | gflags | {"-q"}
        for w in words[i + 1:]:
            if w in ("|", "&&", ";", ">", "2>", "&", "||") or w.startswith(">"):
                break
            if w.startswith("--"):
                f = w.split("=")[0]
                if f == "--" or "..." in f or "…" in f:
                    continue
                if f not in flags:
                    self.find(doc, n, f"`codetalker {' '.join(path)} {f}`: no such option "
                                      f"(codetalker {' '.join(path)} --help)")

    # ---- one document
    def check_doc(self, doc):
        path = os.path.join(self.root, doc)
        text = open(path, encoding="utf-8").read()
        base_dir = os.path.dirname(doc)
        own = {slug(h) for h in headings(text)}
        own_titles = {h.strip("` ").lower() for h in headings(text)}
        fenced = False
        lines = text.splitlines()
        k = 0
        while k < len(lines):
            n, line = k + 1, lines[k]
            k += 1
            if line.startswith("```"):
                fenced = not fenced
                continue
            if SPEC_RE.search(line):
                self.find(doc, n, "cites ../shared/SPEC.md, which is not in the repository "
                                  "(cite the repository's own docs)")
            for target in LINK_RE.findall(line) if not fenced else []:
                self.check_link(doc, n, target, base_dir, own)
            words = PATH_RE.findall(line)
            for w in words:
                if "<" in w or ">" in w:
                    continue
                self.check_path(doc, n, w, base_dir)
            if not fenced:
                for title in QUOTED_SECTION_RE.findall(line):
                    t = title.strip().lower()
                    if not any(h == t or h.startswith(t + " ") or h.startswith(t + ":") for h in own_titles):
                        self.find(doc, n, f"points at section \"{title}\", which is not a heading of {doc}")
            if self.cli:
                if fenced:
                    full = line
                    while full.rstrip().endswith("\\") and k < len(lines):  # continued command lines
                        full = full.rstrip()[:-1] + " " + lines[k]
                        k += 1
                    self.check_command(doc, n, full)
                else:
                    for flag, stated in DOC_DEFAULT_RE.findall(line):
                        self.check_default(doc, n, flag, stated)
                    for span in CODE_SPAN_RE.findall(line):
                        if re.match(r"^(?:\S*/)?codetalker\s", span):
                            self.check_command(doc, n, span)
                        elif re.fullmatch(r"--[a-z0-9][a-z0-9-]*(?:[ =].*)?", span):
                            f = span.split()[0].split("=")[0]
                            if f not in self.every_flag() and f not in FOREIGN_FLAGS:
                                self.find(doc, n, f"`{f}`: no command has this option")

    # ---- one source file: citations in its comments and strings
    def check_source(self, src):
        try:
            text = open(os.path.join(self.root, src), encoding="utf-8").read()
        except (OSError, UnicodeDecodeError):
            return
        for n, line in enumerate(text.splitlines(), 1):
            if SPEC_RE.search(line):
                self.find(src, n, "cites ../shared/SPEC.md, which is not in the repository "
                                  "(cite the repository's own docs)")
            for d in DOC_PATH_RE.findall(line):
                if not os.path.isfile(os.path.join(self.root, d)):
                    self.find(src, n, f"names {d}, which is not in the repository")

    def check_link(self, doc, n, target, base_dir, own):
        if "://" in target or target.startswith("mailto:"):
            return
        file_part, _, anchor = target.partition("#")
        if file_part:
            self.check_path(doc, n, file_part, base_dir, link=True)
        if anchor:
            if file_part:
                other = os.path.normpath(os.path.join(self.root, base_dir, file_part))
                if not os.path.isfile(other) or not other.endswith(".md"):
                    return
                anchors = {slug(h) for h in headings(open(other, encoding="utf-8").read())}
            else:
                anchors = own
            if anchor not in anchors:
                self.find(doc, n, f"links to #{anchor}, which is not a heading of {file_part or doc}")


def list_sources(root):
    out = []
    for top in SOURCE_DIRS:
        for dirpath, dirnames, filenames in os.walk(os.path.join(root, top)):
            dirnames[:] = [d for d in dirnames if d != "node_modules" and not d.startswith(".")]
            for f in filenames:
                rel = os.path.relpath(os.path.join(dirpath, f), root)
                if f.endswith(SOURCE_EXT) and not any(k in rel for k in SOURCE_SKIP):
                    out.append(rel)
    return sorted(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap.add_argument("--cli", default="", help="the codetalker binary: check commands and flags too")
    ap.add_argument("--source", action="append", default=[],
                    help="a source file to check (repeatable; default with no documents: every source)")
    ap.add_argument("docs", nargs="*", help="documents to check (default: README.md, docs/*.md, models/README.md)")
    a = ap.parse_args()
    docs = a.docs or DOCS + sorted(os.path.relpath(p, a.root) for p in glob.glob(os.path.join(a.root, "docs", "*.md")))
    sources = a.source or ([] if a.docs else list_sources(a.root))
    c = Checker(a.root, a.cli)
    for d in docs:
        c.check_doc(d)
    for src in sources:
        c.check_source(src)
    for f in c.findings:
        print(f)
    print(f"check_docs: {len(docs)} documents, {len(sources)} sources, {len(c.findings)} findings", file=sys.stderr)
    return 1 if c.findings else 0


if __name__ == "__main__":
    sys.exit(main())
