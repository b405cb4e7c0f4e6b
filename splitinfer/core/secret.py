"""The swarm's master secret: where it comes from, and the one place it is turned into bytes.

Resolution order: ``--secret-file FILE``, then the ``SPLITINFER_SECRET`` environment variable,
then (for a launch that starts its own workers) a fresh random secret. The secret is never put
on a command line (``ps`` shows those) or printed. The coordinator holds it; every key of the
swarm is derived from it (:mod:`splitinfer.core.keyring`), and so is the CA that ``--tls``
certificates come from (:mod:`splitinfer.core.pki`). Workers get a member's credential made
from it (:mod:`splitinfer.core.credential`), not the secret itself.
"""
from __future__ import annotations

import os
import secrets
from pathlib import Path

from splitinfer.core.errors import UserError

ENV = "SPLITINFER_SECRET"
#: Shortest secret accepted (bytes of text): guessable secrets defeat the point.
MIN_LEN = 16


def _checked(text: str, where: str) -> bytes:
    text = text.strip()
    if len(text) < MIN_LEN:
        raise UserError(f"the swarm secret from {where} is shorter than {MIN_LEN} characters")
    return text.encode()


def resolve(secret_file: str | None, generate: bool) -> bytes:
    """The swarm secret as bytes; a one-line error when none is given and none may be made."""
    if secret_file:
        path = Path(secret_file)
        if not path.is_file():
            raise UserError(f"--secret-file {secret_file}: no such file")
        try:
            return _checked(path.read_text(), f"--secret-file {secret_file}")
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"cannot read --secret-file {secret_file}: {exc}") from None
    if os.environ.get(ENV):
        return _checked(os.environ[ENV], f"${ENV}")
    if generate:
        return secrets.token_hex(32).encode()
    raise UserError(f"no swarm secret: pass --secret-file FILE or set {ENV} "
                    "(the same one the coordinator uses)")

