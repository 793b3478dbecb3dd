"""The README and docs/: every relative link resolves, and the scripting reference is the code's
(signatures and the first line of each docstring, generated here and compared)."""

import inspect
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")
API_CALLS = ("detect", "build", "bake", "restore", "live", "set_colliders", "add_body_colliders", "parse_sides",
             "parse_duration")


def slug(heading):
    """A Markdown heading's anchor as GitHub makes it."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path):
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.*)$", path.read_text(), re.M)}


def test_every_link_in_the_readme_and_docs_resolves():
    broken = []
    for doc in DOCS:
        for target in LINK.findall(doc.read_text()):
            if re.match(r"^[a-z]+://", target) or target.startswith("mailto:"):
                continue
            file_part, _, anchor = target.partition("#")
            path = (doc.parent / file_part).resolve() if file_part else doc
            if not path.exists():
                broken.append(f"{doc.name}: {target} (no such file)")
            elif anchor and path.suffix == ".md" and anchor not in anchors(path):
                broken.append(f"{doc.name}: {target} (no such heading)")
    assert not broken, broken


def test_the_readme_is_a_manual_of_at_most_400_lines():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 400
    for word in ("run K", "this session", "callgrind"):
        assert word not in text, word


def api_reference():
    """The scripting reference's block: each call's signature (annotations left out) and the
    first paragraph of its docstring."""
    from relaxed_hand_addon import api

    lines = []
    for name in API_CALLS:
        fn = getattr(api, name)
        sig = inspect.signature(fn)
        params = [p.replace(annotation=inspect.Parameter.empty) for p in sig.parameters.values()]
        text = str(sig.replace(parameters=params, return_annotation=inspect.Signature.empty))
        doc = " ".join(inspect.getdoc(fn).split("\n\n")[0].split())
        lines.append(f"- `{name}{text}`: {doc}")
    return "\n".join(lines)


def test_the_scripting_reference_is_the_codes():
    text = (ROOT / "docs" / "scripting-api.md").read_text()
    block = text.split("<!-- api-reference -->", 1)[1].split("<!-- /api-reference -->", 1)[0].strip()
    expected = api_reference()
    assert block == expected, "docs/scripting-api.md's reference block should read:\n" + expected


def python_blocks(path):
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


def test_the_core_example_in_the_docs_runs_as_written(tmp_path):
    import subprocess
    import sys

    blocks = python_blocks(ROOT / "docs" / "scripting-api.md")
    assert blocks
    for code in blocks:
        out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                             env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
        assert out.returncode == 0, out.stderr[-2000:]


def command_lines():
    """Every command-line example of the README and docs/: (file, the arguments after the
    command's name)."""
    out = []
    for doc in DOCS:
        for block in re.findall(r"```\n(.*?)```", doc.read_text(), re.S):
            joined = re.sub(r"\\\n\s*", " ", block)
            for line in joined.splitlines():
                line = line.split("#", 1)[0].strip()
                for prefix in ("python -m relaxed_hand_addon ", "blender -b -c relaxed_hand "):
                    if line.startswith(prefix):
                        out.append((doc.name, line[len(prefix):]))
    return out


# A usage line's placeholders, as a user would fill them in.
METAVARS = {"N": "2", "D": "24f", "P": "physiological", "DEG": "2", "A:B": "1:10", "CMD": "python"}


def test_the_command_line_examples_parse():
    """The examples use options the command line has (a usage line's [optional] parts and
    alternatives are read as written, one alternative each)."""
    import shlex

    from relaxed_hand_addon import cli

    parser = cli.build_parser()
    examples = command_lines()
    assert len(examples) >= 5
    for name, args in examples:
        words = re.sub(r"\[([^\]]*)\]", r"\1", args)  # usage lines: take the optional parts
        words = re.sub(r"(\S+)\|\S+", r"\1", words)  # and the first of each alternative
        words = words.replace("...", "")
        argv = [METAVARS.get(w, w) for w in shlex.split(words)]
        try:
            parser.parse_args(argv)
        except (SystemExit, cli.CliError) as exc:
            raise AssertionError(f"{name}: {args!r} does not parse ({exc})") from None
