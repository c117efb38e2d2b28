"""MkDocs hooks (mkdocs.yml `hooks:`): the generated pages are added to the site as it is built,
from `fidelity.docs_site` and `bench.measured`; none of them is a file in docs/."""

from __future__ import annotations

from typing import Any

from mkdocs.structure.files import File, Files

_DOC: dict[str, Any] = {}


def _measured(config: Any) -> Any:
    """bench/measured.py (a script in a folder that is not a package) loaded by its path, once."""
    if "measured" in _DOC:
        return _DOC["measured"]
    import importlib.util
    from pathlib import Path

    path = Path(config.config_file_path).parent / "bench" / "measured.py"
    spec = importlib.util.spec_from_file_location("bench_measured", path)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    _DOC["measured"] = mod
    return mod


def on_files(files: Files, config: Any) -> Files:
    from fidelity.docs_site import api_markdown, cli_markdown, openapi, openapi_json

    doc = _DOC["openapi"] = openapi()
    pages = {
        "reference/cli.md": cli_markdown(),
        "reference/api.md": api_markdown(doc),
        "reference/openapi.json": openapi_json(doc),
        "measured.md": _measured(config).measured_markdown(),
    }
    for uri, content in pages.items():
        files.append(File.generated(config, uri, content=content))
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    from fidelity.docs_site import expand_markers

    return _measured(config).expand_quotes(expand_markers(markdown, _DOC["openapi"]))
