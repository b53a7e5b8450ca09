"""The README's Python snippets run as written, in order, in one namespace."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def _snippets() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def test_the_readme_has_python_snippets():
    # The regular expression must find what the next test runs: an empty list would
    # make it pass on nothing.
    snippets = _snippets()
    assert len(snippets) >= 3
    assert any("from cvip_sim import" in s for s in snippets)


@pytest.mark.slow
def test_the_readme_snippets_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, code in enumerate(_snippets()):
        exec(compile(code, f"README.md snippet {i + 1}", "exec"), namespace)
    # What the snippets promise: a 1 kHz model, a campaign file, a VAF table per position.
    assert namespace["G"].dt == pytest.approx(1e-3)
    assert (tmp_path / "campaign.h5").is_file()
    table = capsys.readouterr().out
    for position in (2, 3, 4):
        assert str(position) in table
    assert "%" in table
