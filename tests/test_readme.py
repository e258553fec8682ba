"""The README's protocol table is the one the DBC generates."""
from __future__ import annotations

from drivers.protocol import Codec, protocol_table
from tests.conftest import ROOT


def test_readme_protocol_table_matches_the_dbc() -> None:
    text = (ROOT / "README.md").read_text()
    start = text.index("-->", text.index("<!-- protocol-table:begin")) + 3
    end = text.index("<!-- protocol-table:end")
    assert text[start:end].strip() == protocol_table(Codec()).strip(), "run `bench protocol` and paste it into the README"


def test_readme_starts_with_the_two_commands() -> None:
    text = (ROOT / "README.md").read_text()
    block = text[text.index("```sh") + 5: text.index("```", text.index("```sh") + 5)]
    commands = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert commands == ["make demo", "make test"]


def test_readme_results_table_is_what_the_paper_campaign_produces(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from bench.config import load_campaign, load_station
    from bench.runner import run_campaign, summary_markdown

    summary = run_campaign(load_campaign("paper"), load_station(None), tmp_path)
    table = summary_markdown(summary).split("\n\n", 1)[1].strip()
    assert table in (ROOT / "README.md").read_text(), "re-run `make demo` and paste runs/demo-paper/summary.md into the README"
