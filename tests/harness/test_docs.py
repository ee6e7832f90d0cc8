"""The documentation cannot go stale silently: every `playfusion` command and flag that README.md and
docs/*.md show exists in the built binary (checked against its own --help), every relative link and every
repository path they name exists, and every config file they name parses."""

import functools
import pathlib
import re
import subprocess

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
PATH_ROOTS = ("config/", "src/", "tests/", "launch_scripts/", "docs/", "msg/", "benches/", ".ci/")
# words that end a command line's subcommand path
GLOBAL_FLAGS_WITH_VALUE = {"--threads"}


def text(page: pathlib.Path) -> str:
    return page.read_text(encoding="utf-8")


@functools.lru_cache(maxsize=None)
def help_of(binary: str, path: tuple) -> str:
    out = subprocess.run([binary, *path, "--help"], capture_output=True, text=True, timeout=60)
    return out.stdout if out.returncode == 0 else ""


def command_lines(page_text: str):
    """Each `playfusion ...` invocation shown: in code blocks and in inline code."""
    spans = re.findall(r"```[a-z]*\n(.*?)```", page_text, flags=re.S) + re.findall(r"`([^`\n]+)`", page_text)
    for span in spans:
        for line in span.replace("\\\n", " ").splitlines():
            for m in re.finditer(r"(?:^|[\s(]|release/|bin/)playfusion((?:\s+[^\s|;&)`]+)+)", line):
                yield m.group(1).split()


def parse(words):
    """(subcommand path, flags) of one invocation; options before the subcommand are global."""
    path, flags, i = [], [], 0
    if words and words[0] == "playfusion":  # `ros2 run playfusion playfusion ...`: the package, then the binary
        words = words[1:]
    while i < len(words):
        w = words[i]
        if w in GLOBAL_FLAGS_WITH_VALUE and not path:
            i += 2
            continue
        if w.startswith("--"):
            if w == "--ros-args":
                break
            flags.append(w.split("=")[0])
        elif not flags and re.fullmatch(r"[a-z][a-z0-9-]*", w) and len(path) < 2:
            path.append(w)
        elif not flags and path:
            pass  # a positional argument
        i += 1
    return path, flags


def subcommand_path(binary, path):
    """The longest prefix of `path` that is a subcommand chain of the binary."""
    known = []
    for word in path:
        listing = help_of(binary, tuple(known))
        commands = re.findall(r"^\s{2}([a-z][a-z0-9-]*)\s", listing.split("Commands:")[-1], flags=re.M) if "Commands:" in listing else []
        if word in commands:
            known.append(word)
        else:
            break
    return known


def documented_invocations():
    for page in PAGES:
        for words in command_lines(text(page)):
            path, flags = parse(words)
            if path:
                yield page.name, path, flags


def test_every_documented_command_and_flag_exists(playfusion_bin):
    binary = str(playfusion_bin)
    problems = []
    seen = 0
    for page, path, flags in documented_invocations():
        known = subcommand_path(binary, path)
        if not known or (len(path) > len(known) and "Commands:" in help_of(binary, tuple(known))):
            problems.append(f"{page}: `playfusion {' '.join(path)}` is not a command")
            continue
        listing = help_of(binary, tuple(known))
        for flag in flags:
            seen += 1
            if not re.search(rf"(^|[\s,]){re.escape(flag)}([\s=,<\[]|$)", listing, flags=re.M):
                problems.append(f"{page}: `playfusion {' '.join(known)} {flag}`: no such flag in `playfusion {' '.join(known)} --help`")
    assert seen > 20, "the check found almost no documented flags: its parser is broken"
    assert not problems, "\n".join(problems)


def test_version_names_the_commit(playfusion_bin):
    out = subprocess.run([str(playfusion_bin), "--version"], capture_output=True, text=True, timeout=30, check=True).stdout
    assert re.fullmatch(r"playfusion \d+\.\d+\.\d+ \(commit ([0-9a-f]{7,}|unknown)\)\n", out), out


def relative_links(page_text):
    for target in re.findall(r"\]\(([^)\s]+)\)", page_text):
        if not re.match(r"[a-z]+://|#|mailto:", target):
            yield target.split("#")[0]


def named_paths(page_text):
    for span in re.findall(r"`([^`\n]+)`", page_text):
        for word in span.split():
            word = word.strip(",;:()'\"").split("::")[0]
            if word.startswith(PATH_ROOTS) and not re.search(r"[<>*{}$\[\]|]|\.\.\.|NAME|RUN_DIR|FILE|DIR", word):
                yield word


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_links_and_named_paths_exist(page):
    missing = []
    for target in relative_links(text(page)):
        if target and not (page.parent / target).exists():
            missing.append(f"link {target}")
    for path in named_paths(text(page)):
        if not (ROOT / path).exists() and not (ROOT / path.rstrip("/")).exists():
            missing.append(f"path {path}")
    assert not missing, f"{page.name} names what does not exist: {sorted(set(missing))}"


def test_every_named_config_file_parses():
    named = {p for page in PAGES for p in named_paths(text(page)) if p.startswith("config/") and p.endswith((".yaml", ".yml", ".json"))}
    assert len(named) > 5
    for p in sorted(named):
        path = ROOT / p
        if path.exists():
            (yaml.safe_load if p.endswith((".yaml", ".yml")) else __import__("json").loads)(path.read_text())


def test_readme_is_short_and_docs_speak_of_the_product():
    assert len(text(ROOT / "README.md").splitlines()) <= 250
    process = re.compile(r"\bsession \d|\bsessions \d|\bissue \d|\bstop \d|this session|last session", re.I)
    files = [*PAGES, *(ROOT / "src").rglob("*.rs"), *(ROOT / "config").rglob("*.yaml"), *(ROOT / "launch_scripts").glob("*")]
    hits = [
        f"{f.relative_to(ROOT)}: {m.group(0)}" for f in files if f.is_file() for m in [process.search(f.read_text(errors="replace"))] if m
    ]
    assert not hits, hits
