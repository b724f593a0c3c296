"""
Check the relative links and anchors in README.md and docs/*.md.

Every relative link in README.md and docs/*.md names a file that exists, and every anchor
(#section) a heading of that file, as GitHub renders them.
"""
from pathlib import Path
import re

import pytest

REPO = next(p for p in Path(__file__).resolve().parents if (p / 'package.xml').is_file())
PAGES = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]
# [text](target) and [text](target "title"), not images of a remote site
LINK = re.compile(r'\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
FENCE = re.compile(r'^(```|~~~).*?^\1', re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r'`[^`\n]*`')
HEADING = re.compile(r'^#{1,6}\s+(.*?)\s*#*\s*$', re.MULTILINE)


def prose(text):
    """Return the page without fenced code blocks and code spans (links there are not links)."""
    return CODE_SPAN.sub('', FENCE.sub('', text))


def anchors(path):
    """
    Return a page's heading anchors as GitHub makes them.

    GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens, -N for
    repeats.
    """
    seen = {}
    out = set()
    for title in HEADING.findall(FENCE.sub('', path.read_text(encoding='utf-8'))):
        title = re.sub(r'\[([^\]]*)\]\([^)]*\)', r'\1', title)
        slug = re.sub(r'[^\w\- ]', '', title.lower()).replace(' ', '-')
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f'{slug}-{count}')
    return out


def relative_links(page):
    for target in LINK.findall(prose(page.read_text(encoding='utf-8'))):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target):
            continue
        yield target


def test_there_are_pages_and_links():
    assert (REPO / 'README.md').is_file()
    assert len(PAGES) > 1
    assert any(True for page in PAGES for _ in relative_links(page))


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(page):
    broken = []
    for target in relative_links(page):
        path_part, _, anchor = target.partition('#')
        path = (page.parent / path_part).resolve() if path_part else page
        if not path.exists():
            broken.append(f'{target}: no file {path}')
        elif anchor and path.suffix == '.md' and anchor not in anchors(path):
            broken.append(f'{target}: no heading #{anchor} in {path.name}')
    assert not broken, f'{page.name}: ' + '; '.join(broken)


def test_the_anchor_rule_matches_github():
    page = REPO / 'docs' / 'cli.md'
    assert '--set-and-scenario-errors' in anchors(page)
    assert '7-studies-rl-attack-control-study' in anchors(REPO / 'docs' / 'SPEC.md')


REPO_PATH = re.compile(r'`((?:test|benchmarks|config|launch|docs|rl_attack_control)/[^`\s]*)`')


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_named_repository_paths_exist(page):
    """
    Check that the repository paths named in code spans exist.

    A file or folder of the repository named in a code span (`test/test_cdr.py`) exists;
    a pattern (`config/params/<node>.yaml`, `benchmarks/*.py`) matches something.
    """
    missing = []
    for name in REPO_PATH.findall(FENCE.sub('', page.read_text(encoding='utf-8'))):
        pattern = re.sub(r'<[^>]+>', '*', name.rstrip('/'))
        if not any(REPO.glob(pattern)):
            missing.append(name)
    assert not missing, f'{page.name} names paths that do not exist: {missing}'
