"""Export the OpenAPI schema: ``python -m app.openapi_export [PATH]`` (default openapi.json);
``--check`` exits 1 when the committed file is stale."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.settings import REPO_ROOT, Settings

DEFAULT_PATH = REPO_ROOT / "openapi.json"


def schema_text() -> str:
    from app.main import create_app

    # the default settings, not the environment: the committed file must not depend on it
    app = create_app(Settings.model_construct())
    return json.dumps(app.openapi(), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("path", nargs="?", default=str(DEFAULT_PATH))
    p.add_argument("--check", action="store_true")
    args = p.parse_args(argv)
    text, path = schema_text(), Path(args.path)
    if args.check:
        if not path.is_file() or path.read_text() != text:
            print(f"{path} is stale: run python -m app.openapi_export", file=sys.stderr)
            return 1
        return 0
    path.write_text(text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
