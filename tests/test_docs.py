"""The README and docs/: every relative link resolves, and the scripting reference is the code's
(signatures and the first line of each docstring, generated here and compared)."""

import inspect
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")
API_CALLS = ("detect", "build", "bake", "restore", "live", "parse_sides", "parse_duration")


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
