"""API key management: ``python -m app.keys create NAME`` prints a new key (stored hashed),
``python -m app.keys list``, ``python -m app.keys revoke PREFIX``."""

from __future__ import annotations

import argparse

from sqlalchemy import select

from app import crud
from app.bootstrap import prepare
from app.db import ApiKeyRow
from app.settings import get_settings


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("create")
    c.add_argument("name")
    sub.add_parser("list")
    r = sub.add_parser("revoke")
    r.add_argument("prefix")
    args = p.parse_args(argv)
    db = prepare(get_settings())
    with db.session() as s:
        if args.cmd == "create":
            row, key = crud.create_api_key(s, args.name)
            print(key)
        elif args.cmd == "list":
            for k in s.scalars(select(ApiKeyRow)):
                print(f"{k.prefix}...  {k.name}  {'revoked' if k.revoked else 'active'}")
        else:
            n = 0
            for k in s.scalars(select(ApiKeyRow).where(ApiKeyRow.prefix.startswith(args.prefix))):
                k.revoked, n = True, n + 1
            s.commit()
            print(f"revoked {n} key(s)")


if __name__ == "__main__":
    main()
