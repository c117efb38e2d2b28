"""The docs site's generated pages: the CLI reference from the argparse parser, the HTTP API from
the service's OpenAPI document, and (through `bench.measured`) the Measured page from the benches'
JSON. `mkdocs build` calls these from `fidelity/docs_hooks.py`, so none of them is typed by hand
and none can disagree with the code it documents.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

FENCE = "```"


def _subparsers(p: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser, str]]:
    out = []
    for action in p._actions:  # argparse keeps its subcommands here and nowhere public
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            out += [(name, sub, helps.get(name, "")) for name, sub in action.choices.items()]
    return out


def _walk(p: argparse.ArgumentParser, path: list[str], out: list[str], depth: int) -> None:
    out.append(f"{'#' * min(depth + 1, 6)} `{' '.join(path)}`\n")
    out.append(f"{FENCE}text\n{p.format_help().rstrip()}\n{FENCE}\n")
    for name, sub, _ in _subparsers(p):
        _walk(sub, [*path, name], out, depth + 1)


def cli_markdown() -> str:
    """Every subcommand's `--help`, as argparse prints it, one section each."""
    import os

    from fidelity.cli import build_parser

    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal: the page must not depend on one
    try:
        return _cli_markdown(build_parser())
    finally:
        if columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = columns


def _cli_markdown(parser: argparse.ArgumentParser) -> str:
    lines = ["# CLI reference\n",
             "Generated from the `fidelity` console script's parser when the docs are built: each "
             "section is exactly what `--help` prints.\n",
             f"{FENCE}text\n{parser.format_help().rstrip()}\n{FENCE}\n"]
    rows = ["| command | what it does |", "| --- | --- |"]
    for name, _sub, help_ in _subparsers(parser):
        rows.append(f"| [`fidelity {name}`](#fidelity-{name}) | {help_.replace('|', '/')} |")
    lines.append("\n".join(rows) + "\n")
    body: list[str] = []
    for name, sub, _ in _subparsers(parser):
        _walk(sub, ["fidelity", name], body, 1)
    return "\n".join(lines + body)


def openapi() -> dict[str, Any]:
    """The service's OpenAPI document, from an app on a throw-away SQLite file (nothing is served)."""
    import os
    import tempfile

    from service.app import create_app
    from service.config import ServiceSettings

    with tempfile.TemporaryDirectory() as tmp:
        env = {k: os.environ.pop(k) for k in list(os.environ) if k.startswith("FIDELITY_")}
        try:
            app = create_app(ServiceSettings(database_url=f"sqlite:///{tmp}/docs.sqlite3"))
            return app.openapi()
        finally:
            os.environ.update(env)


def _schema_name(s: dict[str, Any], base: str = "") -> str:
    """A schema's type in words; another schema is a link to its section of the API page (`base`:
    that page's path from the linking page, empty on the page itself)."""
    if "$ref" in s:
        name = s["$ref"].rsplit("/", 1)[-1]
        return f"[`{name}`]({base}#{name.lower()})"
    if "anyOf" in s:
        return " or ".join(_schema_name(x, base) for x in s["anyOf"])
    if s.get("type") == "array":
        return f"array of {_schema_name(s.get('items', {}), base)}"
    return f"`{s.get('type', 'any')}`"


def _fields(schema: dict[str, Any], base: str = "") -> list[str]:
    req = set(schema.get("required", []))
    rows = ["| field | type | required | description |", "| --- | --- | --- | --- |"]
    for name, prop in schema.get("properties", {}).items():
        desc = str(prop.get("description", "")).replace("|", "/").replace("\n", " ")
        bounds = [f"{k} {prop[k]}" for k in ("minimum", "exclusiveMinimum", "maximum", "maxLength",
                                               "pattern") if k in prop]
        if bounds:
            desc += f" ({'; '.join(str(b).replace('|', '/') for b in bounds)})"
        rows.append(f"| `{name}` | {_schema_name(prop, base)} | {'yes' if name in req else ''} | {desc} |")
    return rows


def schema_table(name: str, doc: dict[str, Any] | None = None, base: str = "reference/api.md") -> str:
    """One component schema's fields as a Markdown table (the Client protocol page's report), its
    types linked to the API reference."""
    doc = doc or openapi()
    return "\n".join(_fields(doc["components"]["schemas"][name], base)) + "\n"


def api_markdown(doc: dict[str, Any] | None = None) -> str:
    """Every operation (method, path, summary, parameters, answers) and every schema's fields."""
    doc = doc or openapi()
    out = ["# HTTP API reference\n",
           f"Generated from the service's OpenAPI document ({doc['info']['title']}, version "
           f"{doc['info']['version']}) when the docs are built. A running server serves the same document "
           "at `/openapi.json`, and browsable at `/docs` and `/redoc` (offline: the assets are the "
           "server's own).\n"]
    for path, item in doc["paths"].items():
        for method, op in item.items():
            if not isinstance(op, dict):
                continue
            out.append(f"## `{method.upper()} {path}`\n")
            if op.get("summary"):
                out.append(f"**{op['summary']}**\n")
            if op.get("description"):
                out.append(op["description"].strip() + "\n")
            if op.get("security"):
                names = sorted({k for s in op["security"] for k in s})
                out.append("Credentials: " + ", ".join(f"`{n}`" for n in names) + "\n")
            params = op.get("parameters", [])
            if params:
                rows = ["| parameter | in | type | required | description |", "| --- | --- | --- | --- | --- |"]
                for prm in params:
                    desc = str(prm.get("description", "")).replace("|", "/").replace("\n", " ")
                    rows.append(f"| `{prm['name']}` | {prm['in']} | {_schema_name(prm.get('schema', {}))} | "
                                f"{'yes' if prm.get('required') else ''} | {desc} |")
                out.append("\n".join(rows) + "\n")
            body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
            if body:
                out.append(f"Body: {_schema_name(body.get('schema', {}))}\n")
            rows = ["| status | answer |", "| --- | --- |"]
            for status, ans in op.get("responses", {}).items():
                rows.append(f"| {status} | {str(ans.get('description', '')).replace('|', '/')} |")
            out.append("\n".join(rows) + "\n")
    out.append("## Schemas\n")
    for name, schema in doc["components"]["schemas"].items():
        out.append(f"### {name}\n")
        if schema.get("description"):
            out.append(schema["description"].strip().replace("\n", " ") + "\n")
        if schema.get("properties"):
            out.append("\n".join(_fields(schema)) + "\n")
        elif "enum" in schema:
            out.append("One of: " + ", ".join(f"`{v}`" for v in schema["enum"]) + "\n")
    return "\n".join(out)


def openapi_json(doc: dict[str, Any] | None = None) -> str:
    return json.dumps(doc or openapi(), indent=2, sort_keys=False) + "\n"


def responses_table(method: str, path: str, doc: dict[str, Any] | None = None) -> str:
    """One operation's answers (status, what it means, the headers it carries)."""
    doc = doc or openapi()
    op = doc["paths"][path][method.lower()]
    rows = [f"`{method.upper()} {path}`:\n", "| status | meaning | headers |", "| --- | --- | --- |"]
    for status, ans in op.get("responses", {}).items():
        hdrs = ", ".join(f"`{h}`" for h in ans.get("headers", {}))
        rows.append(f"| {status} | {str(ans.get('description', '')).replace('|', '/')} | {hdrs} |")
    return "\n".join(rows) + "\n"


def histogram_edges() -> str:
    from contracts.frame_histogram import FRAME_TIME_EDGES_MS

    return "    " + ", ".join(f"{e:g}" for e in FRAME_TIME_EDGES_MS) + "\n"


def expand_markers(markdown: str, doc: dict[str, Any]) -> str:
    """The generated parts of a hand-written page: `<!-- schema NAME -->`, `<!-- responses METHOD
    PATH -->`, `<!-- histogram edges -->`, `<!-- service settings -->`."""
    import re

    markdown = re.sub(r"<!-- schema (\w+) -->", lambda m: schema_table(m.group(1), doc), markdown)
    markdown = re.sub(r"<!-- responses (\w+) (\S+) -->", lambda m: responses_table(m.group(1), m.group(2), doc),
                      markdown)
    if "<!-- service settings -->" in markdown:
        markdown = markdown.replace("<!-- service settings -->", settings_table())
    return markdown.replace("<!-- histogram edges -->", histogram_edges())


def settings_table() -> str:
    """Every `FIDELITY_*` setting of the service: its default and what it does (service.config)."""
    from service.config import ServiceSettings

    rows = ["| variable | default | what |", "| --- | --- | --- |"]
    for name, f in ServiceSettings.model_fields.items():
        default = f.default_factory() if f.default_factory is not None else f.default  # type: ignore[call-arg]
        shown = "(empty)" if default in ("", []) else f"`{default}`"
        desc = (f.description or "").replace("|", "/").replace("\n", " ")
        rows.append(f"| `FIDELITY_{name.upper()}` | {shown} | {desc} |")
    return "\n".join(rows) + "\n"
