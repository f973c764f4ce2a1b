"""The documentation site: `make docs` builds it warning-free, and it works from file://.

The build runs the Makefile's own command (tools/check_docs_site.py reads it), so the test
sees every warning `make docs` would fail on. The browser check needs headless Chromium
(Debian package ``chromium``; .ci/run installs it when it can) and skips without it.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings_handlers.python")

_spec = importlib.util.spec_from_file_location("check_docs_site",
                                               ROOT / "tools" / "check_docs_site.py")
site_check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(site_check)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    site_dir = tmp_path_factory.mktemp("docs") / "site"
    out = site_check.build(site_dir)
    return site_dir, out


def test_make_docs_builds_without_warnings(site):
    site_dir, out = site
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    assert "WARNING" not in log, log[-3000:]
    api = (site_dir / "api.html").read_text()
    assert "select_causal_state" in api and "ICPResult" in api


def test_the_build_command_fails_on_a_warning(tmp_path):
    """The check can see a failure: the same command on a page with a dangling reference."""
    import sys

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text("See [`nothing`][no.such.object].\n")
    (tmp_path / "mkdocs.yml").write_text("site_name: t\nplugins:\n  - mkdocstrings\n")
    cmd = site_check.make_docs_command(tmp_path / "site", sys.executable)
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "no.such.object" in out.stdout + out.stderr


def test_make_docs_command_is_the_makefiles():
    cmd = site_check.make_docs_command(Path("/x"), "PY")
    recipe = (ROOT / "Makefile").read_text().split("\ndocs:", 1)[1]
    assert cmd[:2] == ["PY", "-m"] and " ".join(cmd[2:-2]) in recipe
    assert "-q" not in cmd and "--quiet" not in cmd and "--strict" in cmd


def test_api_reference_has_no_raw_markup(site):
    """Cross-references render as links, doctests as code, never as Sphinx/RST text."""
    site_dir, _ = site
    for page in site_dir.glob("*.html"):
        text = page.read_text()
        roles = re.findall(r":(?:func|class|meth|attr|mod|data|obj|exc):`?[\w.~]+", text)
        assert not roles, (page.name, roles[:5])
        # a cross-reference autorefs could not resolve stays as literal [`x`][target]
        assert not re.findall(r"\[<code>[^<]*</code>\]\[", text), page.name
        outside_code = re.sub(r"<pre\b.*?</pre>|<code\b.*?</code>", "", text, flags=re.S)
        assert "&gt;&gt;&gt;" not in outside_code, page.name
    api = (site_dir / "api.html").read_text()
    assert 'href="#icp_rl.icp"' in api  # e.g. [`icp_rl.icp`][...] links


def test_docstring_examples_are_in_examples_sections():
    """griffe renders doctests as code only inside an Examples section."""
    griffe = pytest.importorskip("griffe")
    pkg = griffe.load("icp_rl", search_paths=[str(ROOT)], docstring_parser="numpy",
                      allow_inspection=False)
    bad = []

    def walk(obj):
        for member in obj.members.values():
            if member.is_alias:
                continue
            if member.docstring is not None:
                bad.extend(member.path for section in member.docstring.parsed
                           if section.kind.value == "text" and ">>>" in str(section.value))
            if member.is_module or member.is_class:
                walk(member)

    walk(pkg)
    assert not bad


def test_site_is_self_contained(site):
    """No folder URLs, no CDN assets, every in-site link and anchor exists (from the HTML)."""
    site_dir, out = site
    assert out.returncode == 0
    assert site_check.static_problems(site_dir) == []


@pytest.mark.skipif(site_check.find_chromium() is None,
                    reason="headless Chromium not installed (Debian: apt-get install chromium)")
def test_site_works_from_disk_in_chromium(site):
    """Every page loads from file:// with all its assets, links resolve, code is coloured."""
    site_dir, out = site
    assert out.returncode == 0
    assert site_check.browser_problems(site_dir, site_check.find_chromium()) == []


@pytest.mark.skipif(site_check.find_chromium() is None,
                    reason="headless Chromium not installed (Debian: apt-get install chromium)")
def test_chromium_check_sees_missing_styles_and_links(site, tmp_path):
    site_dir, _ = site
    broken = tmp_path / "site"
    shutil.copytree(site_dir, broken)
    for page in broken.glob("*.html"):
        if page.name != "index.html":
            page.unlink()
    shutil.rmtree(broken / "css")
    (broken / "assets" / "pygments.css").unlink()
    problems = site_check.browser_problems(broken, site_check.find_chromium())
    assert any("failed to load" in p and "pygments.css" in p for p in problems)
    assert any("not coloured" in p for p in problems)
    assert any("missing file" in p and "api.html" in p for p in problems)
