"""Check the docs against the repository: links, the repository's paths they name, and the commands they show.

    python benchmarks/check_docs.py                     # README.md, docs/**/*.md and results/README.md
    python benchmarks/check_docs.py docs/envs.md        # only these files
    python benchmarks/check_docs.py --no-commands       # links and paths only (a second)

It prints one line per problem, `FILE:LINE: message`, and exits 1 if there is one; otherwise one line that says
how many links, paths and commands it checked. A file to check that does not exist is one line and exit 2.
tests/test_docs.py runs it on the repository in CI. What it checks, and the few rules that decide what it
skips (a doc that trips a rule wrongly is rewritten the way the rule describes, there is no allowlist):

1. Links. Every relative link `[text](path)`, `[text](path#anchor)`, `[text](#anchor)` and `![alt](path)`,
   and every reference definition `[name]: path`, outside code, resolves against the doc's own directory (a
   leading `/` against the repository root) to a file or directory that exists. An anchor into a .md file
   must be one of its headings' GitHub anchors (lower case, punctuation but `-` and `_` dropped, each space a
   `-`, a repeated heading `-1`, `-2`, ...) or an `<a id=...>`/`<a name=...>`; `#L10` or `#L10-L20` into
   another file needs that many lines. Links with a scheme (https:, mailto:) are not fetched.
2. Paths. Every token of an inline code span and of a code block that looks like a path of this repository
   must exist, relative to the repository root or to the doc's directory. A token looks like one when it
   ends in one of EXTENSIONS, or when it has a `/` and its first part is an entry of the repository's top
   level (`envs/`, `tests/data/x.json`, `.ci/run`; `charts/SPS` or `losses/qf1_loss` are not paths). A
   suffix `:12`, `:12-30` or `:29,100` is a line number: the file must have that many lines. `{a,b}` is
   expanded as the shell does. A file name alone (no `/`) may also be a file of that name anywhere in the
   repository (a run's `eval.csv`, `config.json`). Skipped:
   - another project's paths: a code span right after a possessive, "safety-gym's `envs/engine.py`",
     "the authors' `train/...`", and the spans listed after it with `,`, `and` or `or` ("rltoolkit's `a.py`,
     `b.py` and `c.py`"). So this repository's paths are written without a possessive before them;
   - generated paths: one that is git-ignored (runs/, .venv/: they exist once a command has run) or that
     holds a placeholder: `<...>`, `*`, `?`, `...`, a `{field}` without a comma, or a word in CAPITALS
     (and digits, `_`) that is not a file name's whole stem (RUN_DIR, DIR/config.json, spp_X.py; README.md
     is a file);
   - absolute paths, URLs, and tokens that start with `-` (flags).
3. Commands. Every line of a fenced or indented code block (inline code gets only the path check) that
   runs a script of this repository, `python X.py ...`, `python benchmarks/X.py ...` or `python -m M ...`
   where M is a module of this repository (python3 alike), is run from the repository root with this Python
   (sys.executable), OMP_NUM_THREADS=1, a timeout, two at a time. Before that the line is cut at `&&`, `||`,
   `;`, `|` and `&` (redirections dropped), a `$ ` prompt, `VAR=value` prefixes (and `nohup`, `time`,
   `env`) and a trailing `# comment` are removed, and a line ending in `\\` is joined with the next. Each
   script's `--help` is run once; then:
   - a script whose --help lists `--dry-run` runs the command with `--dry-run` added (before a bare `--`),
     which must exit 0;
   - any other script's command, and a command with a placeholder (`<...>`, `*`, a CAPITALS word as in 2:
     `--slurm-partition PART`; or an alternative or option in brackets, `[--a | --b]`) or with `--resume`
     (which needs a run on disk), is not run: each of its `--flags` must be listed by the script's --help
     (--help alone would exit 0 whatever else the line says);
   - a script whose first argument is another script of this repository wraps it
     (`python benchmarks/run_profile.py spp_td3.py --env Ant-v4`): the rest is checked as that script's
     command (`python spp_td3.py --env Ant-v4`);
   - flags after a bare `--` go to the training scripts the command launches (benchmark.py, compare.py):
     each must be listed by the --help of every script named by its `--scripts`, or of spp_td3.py when
     it names none.
   Identical commands run once. Other commands (pip, git, bash X.sh, sbatch, python -m pytest) get only
   the path check of 2.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import glob
import io
import os
import re
import shlex
import subprocess
import sys
import time
import urllib.parse
from dataclasses import dataclass, field

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXTENSIONS = (".py", ".md", ".json", ".csv", ".yaml", ".yml", ".sh", ".toml", ".txt", ".xml", ".png", ".pdf")
TIMEOUT_S = 180

LIST_ITEM = re.compile(r"^(\s*)([-*+]|\d{1,9}[.)])(\s+)")
FENCE = re.compile(r"^(\s*)(`{3,}|~{3,})")
# fenced blocks shown, not checked: a patch (its a/ and b/ paths), commands run outside the repository (a copy)
SHOWN_ONLY = ("diff", "console")
CODE_SPAN = re.compile(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)", re.S)
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^\s)<>]*)>?(?:\s+\"[^\"]*\"|\s+'[^']*')?\s*\)")
REF_DEF = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.M)
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)(?:\s+#+)?\s*$")
HTML_ANCHOR = re.compile(r"<a\s[^>]*(?:id|name)\s*=\s*[\"']([^\"']+)[\"']", re.I)
POSSESSIVE = re.compile(r"\w['’]s?\s+$")  # safety-gym's, the authors'
LIST_GLUE = re.compile(r"^\s*(,|,?\s+and|,?\s+or)\s+$")
PATH_TOKEN = re.compile(r"(?P<path>[\w.\-/{},*<>?]+?)(?::(?P<lines>\d+(?:-\d+)?(?:,\d+(?:-\d+)?)*))?")
CAPS = re.compile(r"(?<![A-Za-z0-9])[A-Z][A-Z0-9_]*(?![a-z0-9])")  # RUN_DIR, NAME, spp_X.py; README.md is a file
PATH_PLACEHOLDER = re.compile(r"<[^<>]*>|\*|\?|\.\.\.|\{[^{},]*\}")
COMMAND_PLACEHOLDER = re.compile(r"<[^<>]*>|\*")
ALTERNATIVE = re.compile(r"\[(\s*--[^\[\]]*)\]")  # [--a | --b], [--flag]
RUNS_SCRIPT = re.compile(r"(?<![\w.-])python3?\s+(-m\s+[\w.]+|[^\s-]\S*\.py)(\s|$)")
ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
SEPARATORS = {"&&", "||", ";", "|", "&", "|&"}
REDIRECTS = {">", ">>", "<", ">&", "&>", "<<", ">|"}
WRAPPERS = {"nohup", "time", "env"}  # `nohup python ...`, `env VAR=1 python ...`


@dataclass
class Doc:
    path: str  # as given
    name: str  # as printed: relative to the root when inside it
    text: str
    prose: str = ""  # the text with code blocks blanked (offsets and line numbers kept)
    code: list[tuple[int, str]] = field(default_factory=list)  # (line number, logical line), continuations joined


@dataclass
class Command:
    doc: str
    line: int
    argv: list[str]  # script (or -m module) and its arguments, as written
    script: str  # the file the command runs
    mode: str = "flags"  # "dry-run" or "flags", decided once the script's --help is known
    passthrough: list[str] = field(default_factory=list)  # the flags after a bare --
    targets: list[str] = field(default_factory=list)  # scripts whose --help must list the passthrough flags
    placeholder: bool = False


class Checker:
    def __init__(self, root: str, timeout: float = TIMEOUT_S, jobs: int = 2):
        self.root, self.timeout, self.jobs = os.path.abspath(root), timeout, jobs
        self.top = set(os.listdir(self.root))
        self.problems: list[tuple[str, int, str]] = []
        self.counts = {"links": 0, "external": 0, "paths": 0, "skipped": 0, "commands": 0, "dry-run": 0, "flags": 0}
        self.lines: dict[str, int] = {}
        self.anchors: dict[str, set[str]] = {}
        self.ignored: dict[str, bool] = {}
        self.basenames: set[str] | None = None

    def problem(self, doc: str, line: int, message: str) -> None:
        self.problems.append((doc, line, message))

    # ------------------------------------------------------------------ reading a doc
    def read(self, path: str) -> Doc:
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except UnicodeDecodeError:
            raise OSError(f"{path} is not UTF-8 text") from None
        absolute = os.path.abspath(path)
        inside = os.path.commonpath([absolute, self.root]) == self.root
        doc = Doc(path, os.path.relpath(absolute, self.root) if inside else path, text)
        prose, code = [], []
        fence, fence_indent, indented, base, prev_blank, block = None, 0, None, 0, True, []
        shown_only = False

        def flush():
            joined, start = "", None
            for number, line in block:
                start = number if start is None else start
                if line.endswith("\\"):
                    joined += line[:-1] + " "
                    continue
                code.append((start, joined + line))
                joined, start = "", None
            if start is not None:
                code.append((start, joined))
            block.clear()

        for number, raw in enumerate(text.split("\n"), 1):
            line = raw.expandtabs(4)
            indent = len(line) - len(line.lstrip(" "))
            blank = not line.strip()
            if fence is not None:
                if re.match(rf"^\s*{re.escape(fence[0])}{{{len(fence)},}}\s*$", line):
                    fence = None
                    flush()
                elif not shown_only:
                    block.append((number, line[min(indent, fence_indent) :].rstrip()))
                prose.append("")
                continue
            if indented is not None:
                if blank or indent >= indented:
                    block.append((number, line[indented:].rstrip()))
                    prose.append("")
                    continue
                indented = None
                flush()
            m = FENCE.match(line)
            if m and len(m.group(1)) < base + 4:
                fence, fence_indent = m.group(2), len(m.group(1))
                shown_only = line[m.end() :].strip() in SHOWN_ONLY
                prose.append("")
                continue
            if not blank and prev_blank and indent >= base + 4:
                indented = base + 4
                block.append((number, line[indented:].rstrip()))
                prose.append("")
                continue
            if not blank:
                item = LIST_ITEM.match(line)
                if item:
                    base = len(item.group(0))
                elif indent < base:
                    base = indent
            prose.append(raw)
            prev_blank = blank
        flush()
        doc.prose, doc.code = "\n".join(prose), [(n, c) for n, c in code if c.strip()]
        return doc

    # ------------------------------------------------------------------ files the docs point at
    def line_count(self, path: str) -> int:
        if path not in self.lines:
            try:
                with open(path, "rb") as f:
                    data = f.read()
                self.lines[path] = data.count(b"\n") + (0 if data.endswith(b"\n") or not data else 1)
            except OSError:
                self.lines[path] = -1
        return self.lines[path]

    def heading_anchors(self, path: str) -> set[str]:
        if path not in self.anchors:
            doc = self.read(path)
            seen: dict[str, int] = {}
            anchors = set(HTML_ANCHOR.findall(doc.text))
            lines = doc.prose.split("\n")
            for i, line in enumerate(lines):
                m = HEADING.match(line)
                title = m.group(2) if m else None
                if not m and i > 0 and lines[i - 1].strip() and re.match(r"^ {0,3}(=+|-+)\s*$", line):
                    title = lines[i - 1].strip()  # a setext heading
                if title is None:
                    continue
                slug = github_slug(title)
                n = seen.get(slug, 0)
                seen[slug] = n + 1
                anchors.add(slug if n == 0 else f"{slug}-{n}")
            self.anchors[path] = anchors
        return self.anchors[path]

    def is_ignored(self, relative: str) -> bool:
        """git-ignored (runs/, .venv/): made by running something, so not checked (False outside a git tree)."""
        if relative not in self.ignored:
            try:
                result = subprocess.run(
                    ["git", "-C", self.root, "check-ignore", "-q", "--no-index", relative],
                    capture_output=True,
                    timeout=30,
                )
                self.ignored[relative] = result.returncode == 0
            except (OSError, subprocess.SubprocessError):
                self.ignored[relative] = False
        return self.ignored[relative]

    # ------------------------------------------------------------------ 1. links
    def check_links(self, doc: Doc) -> None:
        prose = CODE_SPAN.sub(lambda m: " " * len(m.group(0)), doc.prose)
        targets = [(m.start(1), m.group(1)) for m in LINK.finditer(prose)]
        targets += [(m.start(1), m.group(1)) for m in REF_DEF.finditer(prose)]
        for offset, target in targets:
            line = prose.count("\n", 0, offset) + 1
            if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", target):
                self.counts["external"] += 1
                continue
            self.counts["links"] += 1
            path, _, anchor = target.partition("#")
            path = urllib.parse.unquote(path)
            if not path:
                resolved = doc.path
            elif path.startswith("/"):
                resolved = os.path.join(self.root, path.lstrip("/"))
            else:
                resolved = os.path.join(os.path.dirname(os.path.abspath(doc.path)), path)
            if not os.path.exists(resolved):
                self.problem(doc.name, line, f"broken link: {target} ({path} does not exist)")
                continue
            if not anchor:
                continue
            if resolved.endswith(".md") and os.path.isfile(resolved):
                if urllib.parse.unquote(anchor).lower() not in self.heading_anchors(resolved):
                    self.problem(doc.name, line, f"broken link: {target} (no heading with anchor #{anchor})")
            elif m := re.fullmatch(r"L(\d+)(?:-L(\d+))?", anchor):
                last = int(m.group(2) or m.group(1))
                if os.path.isfile(resolved) and self.line_count(resolved) < last:
                    count = self.line_count(resolved)
                    self.problem(doc.name, line, f"broken link: {target} ({path} has {count} lines)")

    # ------------------------------------------------------------------ 2. paths
    def looks_like_path(self, path: str) -> bool:
        if path.endswith(EXTENSIONS):
            return not os.path.basename(path).startswith(".")  # `.md` alone is a kind of file, not a file
        return "/" in path and path.split("/", 1)[0] in self.top

    def names(self) -> set[str]:
        """The file names anywhere in the repository (git's tracked and untracked, not ignored)."""
        if self.basenames is None:
            try:
                listed = subprocess.run(
                    ["git", "-C", self.root, "ls-files", "-co", "--exclude-standard"],
                    capture_output=True,
                    text=True,
                    timeout=60,
                    check=True,
                ).stdout.splitlines()
            except (OSError, subprocess.SubprocessError):
                walk = os.walk(self.root)  # not a git tree: every file but those under hidden directories
                listed = [f for top, _, files in walk if "/." not in top[len(self.root) :] for f in files]
            self.basenames = {os.path.basename(f) for f in listed}
        return self.basenames

    def check_token(self, doc: Doc, line: int, token: str) -> None:
        token = token.lstrip("\"'([").rstrip("\"'),;:.]")
        for part in token.split("="):
            m = PATH_TOKEN.fullmatch(part)
            if not m or part.startswith(("-", "/", "~")):
                continue
            path = m.group("path")
            path = path[2:] if path.startswith("./") else path
            if not self.looks_like_path(path):
                continue
            if has_placeholder(path, PATH_PLACEHOLDER):
                self.counts["skipped"] += 1
                continue
            for one in expand_braces(path):
                self.check_path(doc, line, one, m.group("lines"))

    def check_path(self, doc: Doc, line: int, path: str, lines: str | None) -> None:
        candidates = [os.path.join(self.root, path), os.path.join(os.path.dirname(os.path.abspath(doc.path)), path)]
        found = next((c for c in candidates if os.path.exists(c)), None)
        if found is None and "/" not in path and path in self.names():
            self.counts["paths"] += 1  # a file name alone: a file of that name somewhere (a run's eval.csv)
            return
        if found is None:
            if self.is_ignored(path):
                self.counts["skipped"] += 1
            else:
                self.counts["paths"] += 1
                self.problem(doc.name, line, f"no such path in the repository: {path}")
            return
        self.counts["paths"] += 1
        if lines:
            last = max(int(n) for n in re.split(r"[-,]", lines))
            count = self.line_count(found) if os.path.isfile(found) else -1
            if count < last:
                what = f"has {count} lines" if count >= 0 else "is not a file"
                self.problem(doc.name, line, f"{path}:{lines}: {path} {what}")

    def check_paths(self, doc: Doc) -> None:
        other = False
        previous_end = None
        for m in CODE_SPAN.finditer(doc.prose):
            content = m.group(2)
            if "\n\n" in content:
                continue
            before = doc.prose[max(0, m.start() - 80) : m.start()]
            if POSSESSIVE.search(before):
                other = True
            elif not (other and previous_end is not None and LIST_GLUE.match(doc.prose[previous_end : m.start()])):
                other = False
            previous_end = m.end()
            line = doc.prose.count("\n", 0, m.start()) + 1
            for token in content.split():
                if other:
                    if PATH_TOKEN.fullmatch(token.rstrip(".,;:")):
                        self.counts["skipped"] += 1
                    continue
                self.check_token(doc, line, token)
        for line, text in doc.code:
            for token in text.split():
                self.check_token(doc, line, token)

    # ------------------------------------------------------------------ 3. commands
    def parse_commands(self, doc: Doc) -> list[Command]:
        commands = []
        for line, text in doc.code:
            text = re.sub(r"^\s*\$\s+", "", text)
            if not RUNS_SCRIPT.search(text):  # python -c "...", or no python at all
                continue
            alternative = bool(ALTERNATIVE.search(text))
            text = ALTERNATIVE.sub(lambda m: m.group(1).replace("|", " "), text)
            try:
                lexer = shlex.shlex(text, posix=True, punctuation_chars=True)
                lexer.whitespace_split = True
                tokens = list(lexer)
            except ValueError as error:
                self.problem(doc.name, line, f"cannot read the command ({error}): {text.strip()}")
                continue
            segment: list[str] = []
            for token in [*tokens, ";"]:
                if token not in SEPARATORS:
                    segment.append(token)
                    continue
                command = self.command(doc, line, segment, alternative)
                if command:
                    commands.append(command)
                segment = []
        return commands

    def command(self, doc: Doc, line: int, tokens: list[str], alternative: bool) -> Command | None:
        words, skip = [], False
        for i, token in enumerate(tokens):
            redirect = token in REDIRECTS or re.fullmatch(r"\d*[<>]+&?", token)
            if skip:
                skip = False
            elif redirect:
                skip = True
            elif not (token.isdigit() and i + 1 < len(tokens) and tokens[i + 1] in REDIRECTS):  # the 2 of 2>&1
                words.append(token)
        while words and (ASSIGNMENT.match(words[0]) or words[0] in WRAPPERS):
            words.pop(0)
        if len(words) < 2 or os.path.basename(words[0]) not in ("python", "python3"):
            return None
        if words[1] == "-m" and len(words) > 2:
            module = words[2].replace(".", "/")
            script = next((f for f in (module + ".py", module + "/__main__.py") if os.path.isfile(self.at(f))), None)
            argv, args = ["-m", words[2]], words[3:]
        elif words[1].endswith(".py") and not words[1].startswith("-"):
            script = words[1] if os.path.isfile(self.at(words[1])) else None  # a missing one: the path check
            argv, args = [words[1]], words[2:]
            if args and args[0].endswith(".py") and os.path.isfile(self.at(args[0])):  # run_profile.py spp_td3.py
                script, argv, args = args[0], [args[0]], args[1:]
        else:
            return None
        if script is None:
            return None
        cut = args.index("--") if "--" in args else len(args)
        own, passthrough = args[:cut], [a for a in args[cut + 1 :] if is_flag(a)]
        targets = []
        if passthrough:
            named = own[own.index("--scripts") + 1 :] if "--scripts" in own else []
            named = [s if s.endswith(".py") else s + ".py" for s in named[: next_flag(named)]]
            targets = [s for s in named if os.path.isfile(self.at(s))] or ["spp_td3.py"]
        placeholder = alternative or any(has_placeholder(a, COMMAND_PLACEHOLDER) for a in own) or "--resume" in own
        return Command(doc.name, line, argv + args, script, "flags", passthrough, targets, placeholder)

    def at(self, relative: str) -> str:
        return os.path.join(self.root, relative)

    def run(self, argv: list[str]) -> tuple[int, str]:
        env = dict(os.environ, OMP_NUM_THREADS="1", COLUMNS="200")
        try:
            result = subprocess.run(
                [sys.executable, *argv],
                cwd=self.root,
                env=env,
                stdin=subprocess.DEVNULL,
                capture_output=True,
                text=True,
                timeout=self.timeout,
            )
        except subprocess.TimeoutExpired:
            return 124, f"timed out after {self.timeout:g} s"
        return result.returncode, result.stdout + result.stderr

    def help(self, commands: list[Command]) -> dict[tuple[str, ...], tuple[int, str, set[str]]]:
        """One --help per script (and per training script a passthrough needs), two at a time."""
        wanted = list(dict.fromkeys([tuple(c.argv[:2] if c.argv[0] == "-m" else c.argv[:1]) for c in commands]))
        wanted += [(t,) for c in commands for t in c.targets if (t,) not in wanted]
        wanted = [w for w in dict.fromkeys(wanted) if w not in HELP_CACHE]

        def timed_help(key):
            start = time.perf_counter()
            result = self.run([*key, "--help"])
            START_S[key] = time.perf_counter() - start
            return result

        with concurrent.futures.ThreadPoolExecutor(self.jobs) as pool:
            for key, (code, output) in zip(wanted, pool.map(timed_help, wanted)):
                HELP_CACHE[key] = (code, output, help_flags(output))
        return HELP_CACHE

    def check_commands(self, commands: list[Command]) -> None:
        helps = self.help(commands)
        runs: dict[tuple[str, ...], list[Command]] = {}
        for c in commands:
            key = tuple(c.argv[:2] if c.argv[0] == "-m" else c.argv[:1])
            code, output, flags = helps[key]
            self.counts["commands"] += 1
            if code != 0:
                self.problem(c.doc, c.line, f"{shown(c.argv)}: --help fails (exit {code}): {last_line(output)}")
                continue
            args = c.argv[len(key) :]
            cut = args.index("--") if "--" in args else len(args)
            for target in c.targets:
                t_code, t_output, t_flags = helps[(target,)]
                missing = [f for f in c.passthrough if f.split("=")[0] not in t_flags]
                if t_code != 0:
                    self.problem(c.doc, c.line, f"{target} --help fails (exit {t_code}): {last_line(t_output)}")
                elif missing:
                    why = f"unknown flag {', '.join(missing)} after -- ({target} --help does not list it)"
                    self.problem(c.doc, c.line, f"{shown(c.argv)}: {why}")
            if "--dry-run" in flags and not c.placeholder:
                c.mode = "dry-run"
                argv = [*key, *args[:cut], *([] if "--dry-run" in args[:cut] else ["--dry-run"]), *args[cut:]]
                runs.setdefault(tuple(argv), []).append(c)
                self.counts["dry-run"] += 1
                continue
            self.counts["flags"] += 1
            missing = [a.split("=")[0] for a in args[:cut] if is_flag(a) and a.split("=")[0] not in flags]
            if missing:
                why = f"unknown flag {', '.join(dict.fromkeys(missing))} ({' '.join(key)} --help does not list it)"
                self.problem(c.doc, c.line, f"{shown(c.argv)}: {why}")
        keys = sorted(runs, key=lambda k: -START_S.get(k[:2] if k[0] == "-m" else k[:1], 0))  # slow starts first
        with concurrent.futures.ThreadPoolExecutor(self.jobs) as pool:
            for argv, (code, output) in zip(keys, pool.map(lambda k: self.run(list(k)), keys)):
                if code == 0:
                    continue
                for c in runs[argv]:
                    key = tuple(c.argv[:2] if c.argv[0] == "-m" else c.argv[:1])
                    flags = helps[key][2]
                    args = c.argv[len(key) :]
                    cut = args.index("--") if "--" in args else len(args)
                    missing = [a.split("=")[0] for a in args[:cut] if is_flag(a) and a.split("=")[0] not in flags]
                    why = f"unknown flag {', '.join(missing)}" if missing else last_line(output)
                    self.problem(c.doc, c.line, f"{shown(list(argv))} failed (exit {code}): {why}")

    # ------------------------------------------------------------------ all of it
    def check_findings(self, doc: Doc, text: str) -> None:
        """README.md's findings table must be what `python benchmarks/claims.py --readme` prints from the committed
        runs: a run committed since, or a hand edit, shows here."""
        sys.path.insert(0, os.path.join(self.root, "benchmarks"))
        import claims

        block = claims.readme_block(text)
        if block is None:
            return
        first, lines = block
        with contextlib.redirect_stderr(io.StringIO()):
            printed = claims.readme_table(claims.evaluate_family(os.path.join(self.root, "results")))
        self.counts["findings"] = 1
        if lines != printed:
            at = next((i for i, (a, b) in enumerate(zip(lines, printed)) if a != b), min(len(lines), len(printed)))
            self.problem(
                doc.name,
                first + at,
                "the findings table differs from what `python benchmarks/claims.py --readme` prints: paste its output "
                "between the two markers",
            )

    def check(self, paths: list[str], commands: bool = True) -> None:
        docs = [self.read(p) for p in paths]
        found = []
        for doc, path in zip(docs, paths):
            self.check_links(doc)
            self.check_paths(doc)
            if os.path.basename(path) == "README.md" and os.path.dirname(os.path.abspath(path)) == self.root:
                with open(path, encoding="utf-8") as f:
                    self.check_findings(doc, f.read())
            found += self.parse_commands(doc) if commands else []
        if found:
            self.check_commands(found)
        self.problems.sort(key=lambda p: (paths_order(p[0], docs), p[1]))

    def summary(self, n_docs: int, commands: bool = True) -> str:
        c = self.counts
        ran = f"{c['commands']} commands ({c['dry-run']} --dry-run, {c['flags']} flags against --help)"
        return (
            f"check_docs: {n_docs} files, {c['links']} links ({c['external']} external not fetched), "
            f"{c['paths']} paths ({c['skipped']} others' or generated skipped), "
            f"{ran if commands else 'commands not checked (--no-commands)'}: no problems"
        )


HELP_CACHE: dict[tuple[str, ...], tuple[int, str, set[str]]] = {}  # one --help per script per process
START_S: dict[tuple[str, ...], float] = {}  # how long each --help took: the dry runs of slow scripts go first


def has_placeholder(text: str, pattern: re.Pattern) -> bool:
    """`pattern`, or a CAPITALS word that is not a file name's whole stem (RUN_DIR, NAME, spp_X.py; not README.md)."""
    if pattern.search(text):
        return True
    for part in re.split(r"[/\s=]", text):
        stem, dot, _ = part.partition(".")
        if any(not (dot and m.start() == 0 and m.end() == len(stem)) for m in CAPS.finditer(part)):
            return True
    return False


def paths_order(name: str, docs: list[Doc]) -> int:
    return next((i for i, d in enumerate(docs) if d.name == name), len(docs))


def github_slug(title: str) -> str:
    """The anchor GitHub gives a heading: its text, lower case, without punctuation but - and _, spaces to -."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", title)  # a link: its text
    parts = re.split(r"(`+[^`]*`+)", text)  # code as written; elsewhere markup and *emphasis* go
    text = "".join(
        p.strip("`") if p.startswith("`") else re.sub(r"(?<!\w)_+|_+(?!\w)", "", re.sub(r"<[^>]+>|\*", "", p))
        for p in parts
    )
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def expand_braces(path: str) -> list[str]:
    m = re.search(r"\{([^{}]*,[^{}]*)\}", path)
    if not m:
        return [path]
    return [p for part in m.group(1).split(",") for p in expand_braces(path[: m.start()] + part + path[m.end() :])]


def help_flags(text: str) -> set[str]:
    """The --flags an argparse or tyro --help lists: those at the start of an option's line."""
    flags = set()
    for line in text.splitlines():
        s = line.strip().strip("│|").strip()
        if s.startswith("-"):
            flags.update(re.findall(r"(?<![\w-])--[A-Za-z0-9][\w.-]*", re.split(r"\s{2,}", s)[0]))
    return flags


def is_flag(token: str) -> bool:
    return re.match(r"^--[A-Za-z0-9]", token) is not None


def next_flag(tokens: list[str]) -> int:
    return next((i for i, t in enumerate(tokens) if t.startswith("-")), len(tokens))


def shown(argv: list[str], width: int = 160) -> str:
    text = shlex.join(["python", *argv])
    return text if len(text) <= width else text[: width - 3] + "..."


def last_line(output: str) -> str:
    """The error's line: tyro draws it in a box, argparse ends with it."""
    lines = [re.sub(r"[│╭╮╰╯─]+", " ", line).strip() for line in output.splitlines()]
    lines = [line for line in lines if line and not line.startswith("For full helptext")]
    errors = [line for line in lines if re.search(r"error|unrecognized|invalid|not|unknown", line, re.I)]
    return (errors or lines or ["(no output)"])[-1]


def default_docs(root: str) -> list[str]:
    docs = [os.path.join(root, "README.md")]
    docs += sorted(glob.glob(os.path.join(root, "docs", "**", "*.md"), recursive=True))
    return docs + [p for p in [os.path.join(root, "results", "README.md")] if os.path.exists(p)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", help="markdown files (default: README.md, docs/**/*.md, results/README.md)")
    parser.add_argument("--root", default=ROOT, help="the repository: its paths are checked, commands run there")
    parser.add_argument("--no-commands", action="store_true", help="check links and paths only")
    parser.add_argument("--timeout", type=float, default=TIMEOUT_S, help="seconds a command may take")
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=2, help="commands run at a time")
    args = parser.parse_args(argv)
    if not os.path.isdir(args.root):
        print(f"check_docs.py: error: --root {args.root} is not a directory", file=sys.stderr)
        return 2
    files = args.files or default_docs(args.root)
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        print(f"check_docs.py: error: no such file: {', '.join(missing)}", file=sys.stderr)
        return 2
    checker = Checker(args.root, timeout=args.timeout, jobs=args.jobs)
    try:
        checker.check(files, commands=not args.no_commands)
    except OSError as error:  # a doc, or a .md one links to, that cannot be read as text
        print(f"check_docs.py: error: {error}", file=sys.stderr)
        return 2
    for name, line, message in checker.problems:
        print(f"{name}:{line}: {message}")
    if checker.problems:
        return 1
    print(checker.summary(len(files), commands=not args.no_commands))
    return 0


if __name__ == "__main__":
    sys.exit(main())
