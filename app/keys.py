"""API keys: storage (salted slow hash + scopes) and their command line.

    python -m app.keys create NAME [--scopes read,write]   # prints the new key once
    python -m app.keys list
    python -m app.keys rotate PREFIX      # a new key with the same name and scopes; old revoked
    python -m app.keys revoke PREFIX      # refused from the next request on, in every process
    python -m app.keys scopes PREFIX read,write

Scopes: ``read`` (GET of values, sessions, jobs, artifacts, models, metrics), ``write`` (score,
plan, sessions, values, jobs), ``admin`` (model activation; implies read and write).

Storage. A key is stored as ``s1$<scopes>$<salt>$<hash>`` in ``api_keys.key_hash``:
``hash = scrypt(key, salt, N=2**14, r=8, p=1, dklen=24)`` with a random 12-byte salt, both
base64url; ``<scopes>`` are letters ``r``, ``w``, ``a``. scrypt is the standard library's salted,
memory-hard KDF (``hashlib.scrypt``), so no dependency is added; the compact ``s1`` tag (these
parameters) rather than ``scrypt$N$r$p$...`` keeps the string within the column's 64 characters
(PostgreSQL enforces ``VARCHAR(64)``), and the scopes live in the same string because the table
has no column for them. Keys stored by older versions as bare SHA-256 hex are still accepted
and rewritten in this format (scopes ``rwa``, what they could do then) on first use.

Lookup: ``prefix`` keeps the first characters of a key (at most 10, and at most a third of it),
which selects the few rows to verify. A verified key is remembered in the process (by its
SHA-256, in memory only) so the KDF runs once per key and process; every request still reads
the row by id, so a revocation or rotation is refused at once.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import hmac
import secrets
import threading
from collections import OrderedDict
from dataclasses import dataclass

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db import ApiKeyRow

SCOPES = ("read", "write", "admin")
_LETTER = {"read": "r", "write": "w", "admin": "a"}
_SCOPE_OF = {v: k for k, v in _LETTER.items()}
SCRYPT_N, SCRYPT_R, SCRYPT_P, SCRYPT_DKLEN = 2**14, 8, 1, 24
TAG = "s1"  # scrypt with the parameters above
DEFAULT_SCOPES = ("read", "write")


@dataclass(frozen=True)
class KeyInfo:
    """A verified, active key."""

    id: str
    name: str
    prefix: str
    scopes: frozenset[str]

    def allows(self, scope: str) -> bool:
        return "admin" in self.scopes or scope in self.scopes


def parse_scopes(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    items = text.split(",") if isinstance(text, str) else list(text)
    out = sorted({s.strip() for s in items if s.strip()}, key=SCOPES.index)
    bad = [s for s in out if s not in SCOPES]
    if bad or not out:
        raise ValueError(f"scopes must be a non-empty subset of {','.join(SCOPES)}, got {text!r}")
    return tuple(out)


def _b64(b: bytes) -> str:
    return base64.urlsafe_b64encode(b).decode().rstrip("=")


def _kdf(key: str, salt: bytes) -> bytes:
    return hashlib.scrypt(
        key.encode(), salt=salt, n=SCRYPT_N, r=SCRYPT_R, p=SCRYPT_P, dklen=SCRYPT_DKLEN
    )


def hash_key(key: str, scopes: tuple[str, ...] | frozenset[str] = DEFAULT_SCOPES) -> str:
    """The stored form ``s1$<scopes>$<salt>$<hash>`` of ``key`` (a fresh salt each call)."""
    salt = secrets.token_bytes(12)
    letters = "".join(_LETTER[s] for s in SCOPES if s in scopes)
    return f"{TAG}${letters}${_b64(salt)}${_b64(_kdf(key, salt))}"


def stored_scopes(stored: str) -> frozenset[str]:
    if "$" not in stored:  # legacy bare sha256: it could do everything
        return frozenset(SCOPES)
    return frozenset(_SCOPE_OF[c] for c in stored.split("$")[1])


def with_scopes(stored: str, scopes: tuple[str, ...]) -> str:
    tag, _, salt, digest = stored.split("$")
    return f"{tag}${''.join(_LETTER[s] for s in SCOPES if s in scopes)}${salt}${digest}"


def verify(key: str, stored: str) -> bool:
    if "$" not in stored:
        return hmac.compare_digest(hashlib.sha256(key.encode()).hexdigest(), stored)
    tag, _, salt, digest = stored.split("$")
    if tag != TAG:
        return False
    raw_salt = base64.urlsafe_b64decode(salt + "=" * (-len(salt) % 4))
    return hmac.compare_digest(_b64(_kdf(key, raw_salt)), digest)


def key_prefix(key: str) -> str:
    """The characters kept in clear to find a key's row: at most 10, at most a third of it."""
    return key[: max(1, min(10, len(key) // 3))]


def new_key() -> str:
    return "samil_" + secrets.token_urlsafe(32)


def _candidates(s: Session, key: str) -> list[ApiKeyRow]:
    prefixes = {key[:n] for n in range(1, 11)}
    return list(s.scalars(select(ApiKeyRow).where(ApiKeyRow.prefix.in_(prefixes))))


def find(s: Session, key: str, include_revoked: bool = False) -> ApiKeyRow | None:
    """The row whose stored hash ``key`` matches (KDF per candidate row)."""
    for row in _candidates(s, key):
        if (include_revoked or not row.revoked) and verify(key, row.key_hash):
            return row
    return None


def create(
    s: Session, name: str, scopes: tuple[str, ...] = DEFAULT_SCOPES, key: str | None = None
) -> tuple[ApiKeyRow, str]:
    """Store a new key (never the key itself). Returns the row and the plaintext key. Storing
    a key that exists already (the bootstrap key at every start) returns its row."""
    key = key or new_key()
    row = find(s, key, include_revoked=True)
    if row is None:
        row = ApiKeyRow(name=name, key_hash=hash_key(key, scopes), prefix=key_prefix(key))
        s.add(row)
        s.commit()
    return row, key


def count(s: Session) -> int:
    return int(s.scalar(select(func.count()).select_from(ApiKeyRow)) or 0)


def by_prefix(s: Session, prefix: str) -> list[ApiKeyRow]:
    """Rows whose prefix starts with ``prefix`` or whose id does."""
    q = select(ApiKeyRow).where(
        ApiKeyRow.prefix.startswith(prefix, autoescape=True)
        | ApiKeyRow.id.startswith(prefix, autoescape=True)
    )
    return list(s.scalars(q))


class KeyVerifier:
    """Verify keys against the database with a per-process memo of verified keys (by SHA-256
    of the key; the KDF is slow on purpose). Each call reads the row by id, so revoked, rotated
    or re-scoped keys take effect at once."""

    def __init__(self, max_entries: int = 1024) -> None:
        self._memo: OrderedDict[str, tuple[str, str]] = OrderedDict()
        self._lock = threading.Lock()
        self.max_entries = max_entries

    def check(self, s: Session, key: str) -> KeyInfo | None:
        digest = hashlib.sha256(key.encode()).hexdigest()
        with self._lock:
            memo = self._memo.get(digest)
        row = None
        if memo is not None:
            row = s.get(ApiKeyRow, memo[0])
            if row is None or row.key_hash.split("$")[-1] != memo[1]:
                row = None  # deleted or re-hashed: verify again
        if row is None:
            row = find(s, key, include_revoked=True)
            if row is None:
                return None
            if "$" not in row.key_hash:  # legacy sha256: upgrade it in place
                row.key_hash = hash_key(key, SCOPES)
                s.commit()
            with self._lock:
                self._memo[digest] = (row.id, row.key_hash.split("$")[-1])
                while len(self._memo) > self.max_entries:
                    self._memo.popitem(last=False)
        if row.revoked:
            return None
        return KeyInfo(row.id, row.name, row.prefix, stored_scopes(row.key_hash))


def main(argv: list[str] | None = None) -> None:
    from app.bootstrap import prepare
    from app.settings import get_settings

    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("create", help="create a key and print it (shown only once)")
    c.add_argument("name")
    c.add_argument("--scopes", default="read,write", help="comma-separated: read,write,admin")
    sub.add_parser("list", help="prefix, id, name, scopes, state of every key")
    r = sub.add_parser("revoke", help="revoke the keys whose prefix (or id) starts with PREFIX")
    r.add_argument("prefix")
    ro = sub.add_parser("rotate", help="new key, same name and scopes; the old one is revoked")
    ro.add_argument("prefix")
    sc = sub.add_parser("scopes", help="set the scopes of a key")
    sc.add_argument("prefix")
    sc.add_argument("scopes")
    args = p.parse_args(argv)
    db = prepare(get_settings())
    with db.session() as s:
        if args.cmd == "create":
            _, key = create(s, args.name, parse_scopes(args.scopes))
            print(key)
        elif args.cmd == "list":
            for k in s.scalars(select(ApiKeyRow).order_by(ApiKeyRow.created)):
                scopes = ",".join(x for x in SCOPES if x in stored_scopes(k.key_hash))
                state = "revoked" if k.revoked else "active"
                print(f"{k.prefix}...  {k.id}  {k.name}  {scopes}  {state}")
        else:
            rows = [k for k in by_prefix(s, args.prefix) if not k.revoked]
            if args.cmd in ("rotate", "scopes") and len(rows) != 1:
                raise SystemExit(f"{len(rows)} active keys match '{args.prefix}'; want exactly 1")
            if args.cmd == "revoke":
                for k in rows:
                    k.revoked = True
                s.commit()
                print(f"revoked {len(rows)} key(s)")
            elif args.cmd == "rotate":
                old = rows[0]
                key = new_key()
                s.add(
                    ApiKeyRow(
                        name=old.name,
                        key_hash=hash_key(key, tuple(stored_scopes(old.key_hash))),
                        prefix=key_prefix(key),
                    )
                )
                old.revoked = True
                s.commit()
                print(key)
            else:
                rows[0].key_hash = with_scopes(rows[0].key_hash, parse_scopes(args.scopes))
                s.commit()
                print(f"{rows[0].prefix}...  {','.join(parse_scopes(args.scopes))}")


if __name__ == "__main__":
    main()
