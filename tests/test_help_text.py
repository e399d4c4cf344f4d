"""A command's help is prose the terminal wraps, not the docstring's own line breaks."""

from typer.testing import CliRunner

from modpack.cli.help_text import reflow
from modpack.cli.main import app


def test_reflow_joins_a_paragraph_and_keeps_examples_and_indented_lines():
    doc = """First line
    of the title.

    One sentence broken
    over two lines.
    Example: modpack a
    Example: modpack b
      an indented line
    - a list item
    - another

    Last paragraph."""
    assert reflow(doc) == ("First line of the title.\n\nOne sentence broken over two lines.\n"
                           "Example: modpack a\nExample: modpack b\n  an indented line\n"
                           "- a list item\n- another\n\nLast paragraph.")


def test_help_wraps_at_the_terminal_not_at_the_docstring():
    """The record docstring breaks its keys sentence after `d discard,`; a wide terminal shows the
    sentence on one line, and the example stays a line of its own."""
    result = CliRunner().invoke(app, ["record", "--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    lines = [line.strip() for line in result.output.splitlines()]
    assert any("d discard, q quit" in line for line in lines), result.output
    assert any(line.startswith("Example: modpack record") for line in lines), result.output
