"""The docs stay true to the code: docs/options.md is generated from the config
classes, every relative link resolves, README stays short, and the user docs speak
of the package (no references to this project's own issue tracker)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def _prose(text: str) -> str:
    """Markdown without fenced code blocks and inline code."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


@pytest.fixture(scope="module")
def options_md():
    return (DOCS / "options.md").read_text()


def test_options_page_is_generated_from_the_config_classes(options_md):
    from rllib_mappg.options_reference import render

    assert options_md == render(), (
        "docs/options.md is out of date with the config classes: run "
        "`python -m rllib_mappg.options_reference --write`")


def test_every_option_of_the_package_is_on_the_options_page(options_md):
    from rllib_mappg.envs import mamujoco, mpe
    from rllib_mappg.algorithms.maddpg.maddpg import MADDPG_RANGES, MADDPGConfig
    from rllib_mappg.algorithms.mappg.mappg import MAPPG_RANGES, MAPPGConfig
    from rllib_mappg.options_reference import NOT_DOCUMENTED, own_option_names
    from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module import MADDPG_MODEL_DEFAULTS
    from rllib_mappg.algorithms.mappg.torch.model_config import ACTOR_DEFAULTS, CRITIC_DEFAULTS

    options = own_option_names(MAPPGConfig, MAPPG_RANGES) | own_option_names(MADDPGConfig, MADDPG_RANGES)
    assert {"aux_interval", "md_t_end", "aux_optimizer", "tau", "replay_buffer_capacity"} <= options
    keys = {*ACTOR_DEFAULTS, *CRITIC_DEFAULTS, *MADDPG_MODEL_DEFAULTS, *mpe._DEFAULTS,
            *mamujoco._DEFAULTS}
    rows = {}
    for line in options_md.splitlines():
        m = re.match(r"\| `(\w+)`", line)
        if m:
            rows.setdefault(m.group(1), []).append(line)
    missing = sorted((options | keys) - set(rows))
    assert not missing, f"not on docs/options.md: {missing}"
    undocumented = sorted(name for name in options | keys
                          if any(line.rstrip(" |").endswith(NOT_DOCUMENTED) for line in rows[name]))
    assert not undocumented, (
        f"no description for {undocumented}: describe them in their class docstring "
        "(`name (default): text`), then regenerate docs/options.md")


def test_options_reference_main_prints_and_writes(tmp_path, monkeypatch, capsys):
    from rllib_mappg import options_reference

    assert options_reference.main([]) == 0
    printed = capsys.readouterr().out
    monkeypatch.setattr(options_reference, "DOCS_PATH", tmp_path / "docs" / "options.md")
    assert options_reference.main(["--write"]) == 0
    assert (tmp_path / "docs" / "options.md").read_text() == printed


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_relative_link_resolves(page):
    text = _prose(page.read_text())
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = target.split("#", 1)[0]
        if not (page.parent / path).exists():
            broken.append(target)
    assert not broken, f"{page.relative_to(ROOT)} links to missing files: {broken}"


def test_docs_index_lists_every_page():
    index = (DOCS / "index.md").read_text()
    linked = set(re.findall(r"\]\(([\w.-]+\.md)\)", index))
    pages = {p.name for p in DOCS.glob("*.md")} - {"index.md"}
    assert pages <= linked, f"docs/index.md does not list {sorted(pages - linked)}"


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 220, f"README.md has {len(lines)} lines; move detail into docs/"


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_user_docs_do_not_cite_the_projects_own_issues(page):
    text = page.read_text()
    # Links to other projects' GitHub issues may stay.
    text = re.sub(r"\[[^\]]*\]\(https?://github\.com/[^)]*\)", "", text)
    text = re.sub(r"https?://github\.com/\S+", "", text)
    hits = re.findall(r".{0,40}(?:\bissue \d+|\bissues? #?\d+).{0,20}", text, flags=re.I)
    # "#49"-style references in prose (code, links and headings' anchors left out).
    prose = re.sub(r"\]\([^)]*\)", "]", _prose(text))
    hits += re.findall(r".{0,40}(?<![\w/&])#\d+\b.{0,20}", prose)
    assert not hits, f"{page.relative_to(ROOT)} refers to issues: {hits}"
