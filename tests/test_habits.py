"""The project's habits: lint, a documentation site that builds without warnings, a short
README that opens with the two set-up commands, one version, and docstrings that speak of the
code as it is."""

import io
import os
import re
import subprocess
import sys
import tokenize
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("symbolic", "linsys", "hardware", "fmu")
SETUP_COMMANDS = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install . && python -m linsys.gsn",
    'python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && python -m pytest',
)
README_LIMIT = 10_000  # bytes


def _run(*args, timeout=300):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env
    )


def test_ruff_finds_nothing():
    """The lint rules of pyproject.toml's [tool.ruff.lint] hold on the whole tree."""
    done = _run("ruff", "check", "--no-cache", ".")
    assert "No module named ruff" not in done.stderr, "ruff is part of the test extra: pip install '.[test]'"
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_tree_is_formatted():
    """``ruff format --check``: the formatter of pyproject.toml's [tool.ruff.format] changes nothing."""
    done = _run("ruff", "format", "--check", "--no-cache", ".")
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_documentation_builds_strictly(tmp_path):
    """mkdocs build --strict: every page, link and docstring renders without a warning."""
    done = _run("mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site"))
    assert "No module named mkdocs" not in done.stderr, "mkdocs is part of the test extra: pip install '.[test]'"
    assert done.returncode == 0, done.stdout + done.stderr
    assert "WARNING" not in done.stderr, done.stderr
    site = tmp_path / "site"
    for page in (
        "index.html",
        "getting_started/index.html",
        "conventions/index.html",
        "reproduction/report/index.html",
        "api/symbolic/index.html",
        "api/hardware/index.html",
    ):
        assert (site / page).is_file(), page
    api = (site / "api" / "symbolic" / "index.html").read_text(encoding="utf-8")
    assert 'id="symbolic.fixed_point.fixed_point"' in api  # rendered from the docstrings


def test_the_readme_is_short_and_opens_with_the_two_setup_commands():
    readme = (ROOT / "README.md").read_bytes()
    assert len(readme) <= README_LIMIT, f"README.md is {len(readme)} bytes; the limit is {README_LIMIT}"
    lines = readme.decode("utf-8").splitlines()
    assert lines[0] == "# swingleg"
    body = [line for line in lines[1:] if line.strip()]
    assert body[:4] == ["```bash", *SETUP_COMMANDS, "```"]
    text = "\n".join(lines)
    assert 'pip install ".[docs]" && mkdocs serve' in text
    assert len(re.findall(r"!\[[^\]]*\]\(docs/figures/[^)]+\)", text)) == 1, "one figure"


def test_every_documentation_link_in_the_readme_exists():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(((?:docs/|CHANGELOG)[^)#]+)", text)
    assert targets
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, missing


def _comments_and_strings(path: Path):
    for token in tokenize.generate_tokens(io.StringIO(path.read_text(encoding="utf-8")).readline):
        if token.type in (tokenize.COMMENT, tokenize.STRING):
            for k, line in enumerate(token.string.splitlines()):
                yield token.start[0] + k, line


def test_docstrings_and_comments_name_no_issue():
    """Docstrings and comments describe the code as it is, not the issue or step it came from."""
    pattern = re.compile(r"\bissues?[\s#-]*\d", re.IGNORECASE)
    found = []
    for folder in (*PACKAGES, "tests", "notebooks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            found += [
                f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
                for n, line in _comments_and_strings(path)
                if pattern.search(line)
            ]
    assert not found, "\n".join(found)


def test_the_version_is_defined_once_and_readable_at_run_time():
    import linsys
    import symbolic

    version = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    assert symbolic.__version__ == linsys.__version__ == version
    assert re.fullmatch(r"\d+\.\d+\.\d+", version)
    literal = re.compile(r"""^\s*__version__\s*=\s*['"]""", re.MULTILINE)
    defined = [
        str(p.relative_to(ROOT))
        for folder in PACKAGES
        for p in (ROOT / folder).rglob("*.py")
        if literal.search(p.read_text(encoding="utf-8"))
    ]
    assert not defined, f"a version literal besides pyproject.toml's: {defined}"
