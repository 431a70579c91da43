"""Credentials: argon2 passwords, signed session cookies, hashed bearer tokens, login throttle.

Login throttle (in memory, per portal process; it resets when the portal restarts). Failures are
counted per account name (case-folded) and per client IP over a sliding window (10 min). Per
name, with n its count:

* n < 3: no delay;
* 3 <= n < 10: the attempt is delayed by min(5 s, 0.5 s * 2**(n - 3)) before the password is
  checked (asyncio.sleep, so other requests go on);
* n >= 10: refused at once with 429 and Retry-After = seconds until the window lets an attempt in.

Per IP the same rule holds with higher thresholds (30 free, 100 to lock out): a classroom often
reaches the portal from one address (a NAT, one lab machine), so one trainee's mistyped password
must not lock the instructor out, while guessing across many accounts from one address is still
slowed and stopped. The stricter of the two decisions applies.

An admitted attempt counts as a failure at once (so concurrent guesses see each other); when it
succeeds, the name's count is cleared and that one attempt is withdrawn from the IP's count (so
one known password cannot reset the IP counter while guessing other accounts). Refused (429)
attempts are not counted. All figures come from PortalSettings.
"""

from __future__ import annotations

import hashlib
import math
import secrets
import string
import time
from collections import defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from itsdangerous import BadSignature, URLSafeTimedSerializer
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from uastb.portal.db import Token, User, utcnow

MIN_PASSWORD_LEN = 8
MAX_PASSWORD_LEN = 1024  # bounds the hashing cost of a request
_PW_ALPHABET = "".join(c for c in string.ascii_letters + string.digits if c not in "Il1O0o")
_COOKIE_SALT = "uastb.portal.session"


class PasswordPolicyError(ValueError):
    """A proposed password is empty, too short or too long."""


def check_password_policy(password: str) -> None:
    """Raise PasswordPolicyError unless MIN_PASSWORD_LEN <= len(password) <= MAX_PASSWORD_LEN."""
    if not password:
        raise PasswordPolicyError("empty password")
    if len(password) < MIN_PASSWORD_LEN:
        raise PasswordPolicyError(f"password shorter than {MIN_PASSWORD_LEN} characters")
    if len(password) > MAX_PASSWORD_LEN:
        raise PasswordPolicyError(f"password longer than {MAX_PASSWORD_LEN} characters")


def make_hasher(
    time_cost: int = 3, memory_kib: int = 65536, parallelism: int = 4
) -> PasswordHasher:
    """An argon2id hasher (defaults are argon2-cffi's RFC 9106 low-memory profile)."""
    return PasswordHasher(time_cost=time_cost, memory_cost=memory_kib, parallelism=parallelism)


DEFAULT_HASHER = make_hasher()


def hash_password(password: str, hasher: PasswordHasher = DEFAULT_HASHER) -> str:
    """The argon2 PHC string ("$argon2id$...") of `password`."""
    return hasher.hash(password)


def verify_password(
    stored_hash: str, password: str, hasher: PasswordHasher = DEFAULT_HASHER
) -> tuple[bool, str | None]:
    """(ok, new_hash): new_hash is set when ok and the stored parameters differ from `hasher`'s."""
    try:
        hasher.verify(stored_hash, password)
    except (VerificationError, InvalidHashError):
        return False, None
    if hasher.check_needs_rehash(stored_hash):
        return True, hasher.hash(password)
    return True, None


_dummy_hashes: dict[tuple[int, int, int], str] = {}


def dummy_verify(password: str, hasher: PasswordHasher = DEFAULT_HASHER) -> None:
    """Spend the time of one verification (for unknown names, so timing does not tell)."""
    key = (hasher.time_cost, hasher.memory_cost, hasher.parallelism)
    if key not in _dummy_hashes:
        _dummy_hashes[key] = hasher.hash(secrets.token_urlsafe(16))
    verify_password(_dummy_hashes[key], password, hasher)


def new_password(length: int = 16) -> str:
    """A random password of `length` letters/digits (ambiguous glyphs left out; ~93 bits at 16)."""
    return "".join(secrets.choice(_PW_ALPHABET) for _ in range(length))


def new_token() -> str:
    """A fresh random token (32 bytes, URL-safe base64)."""
    return secrets.token_urlsafe(32)


def token_digest(token: str) -> str:
    """The sha256 hex digest under which a token is stored."""
    return hashlib.sha256(token.encode()).hexdigest()


def sign_cookie(secret_key: str, token: str) -> str:
    """The signed, timestamped cookie value carrying `token`."""
    return URLSafeTimedSerializer(secret_key, salt=_COOKIE_SALT).dumps(token)


def read_cookie(secret_key: str, value: str, max_age_s: int) -> str | None:
    """The token inside a cookie value, or None if the signature is bad or older than max_age_s."""
    try:
        token = URLSafeTimedSerializer(secret_key, salt=_COOKIE_SALT).loads(
            value, max_age=max_age_s
        )
    except BadSignature:  # SignatureExpired is a subclass
        return None
    return token if isinstance(token, str) else None


def issue_token(s: Session, user: User, kind: str, ttl_s: int) -> str:
    """Store the digest of a new `kind` ("bearer" | "cookie") token for `user`; return the token."""
    purge_expired(s)
    raw = new_token()
    now = utcnow()
    s.add(
        Token(
            user_id=user.id,
            kind=kind,
            token_hash=token_digest(raw),
            created_at=now,
            expires_at=now + timedelta(seconds=ttl_s),
        )
    )
    s.flush()
    return raw


def lookup_token(s: Session, raw: str, kind: str) -> tuple[Token, User] | None:
    """The live token of `kind` and its enabled user, or None."""
    row = s.execute(
        select(Token, User)
        .join(User, Token.user_id == User.id)
        .where(Token.token_hash == token_digest(raw), Token.kind == kind)
    ).first()
    if row is None:
        return None
    tok, user = row
    if tok.expires_at <= utcnow() or user.disabled:
        return None
    return tok, user


def live_token_roles(s: Session, token_ids: set[int]) -> dict[int, str]:
    """Of the given token ids, those still live (not revoked or expired, user enabled): their
    user's current role."""
    if not token_ids:
        return {}
    rows = s.execute(
        select(Token.id, User.role)
        .join(User, Token.user_id == User.id)
        .where(Token.id.in_(token_ids), Token.expires_at > utcnow(), User.disabled.is_(False))
    ).all()
    return {int(tid): str(role) for tid, role in rows}


def revoke_token(s: Session, token_id: int) -> None:
    """Delete one token."""
    s.execute(delete(Token).where(Token.id == token_id))


def revoke_all(s: Session, user_id: int) -> None:
    """Delete every token of a user (password change, disable)."""
    s.execute(delete(Token).where(Token.user_id == user_id))


def purge_expired(s: Session) -> None:
    """Delete expired tokens."""
    s.execute(delete(Token).where(Token.expires_at <= utcnow()))


@dataclass(frozen=True)
class ThrottleDecision:
    """What to do with a login attempt: wait `delay_s` first, or refuse (retry_after_s set)."""

    delay_s: float = 0.0
    retry_after_s: int | None = None


@dataclass
class LoginThrottle:
    """Sliding-window failure counter per name and per IP (policy in the module docstring)."""

    free_failures: int = 3
    lockout_failures: int = 10
    ip_free_failures: int = 30
    ip_lockout_failures: int = 100
    window_s: float = 600.0
    base_delay_s: float = 0.5
    max_delay_s: float = 5.0
    clock: Callable[[], float] = time.monotonic
    _fails: defaultdict[str, deque[float]] = field(default_factory=lambda: defaultdict(deque))

    def _keys(self, name: str, ip: str | None) -> list[str]:
        keys = [f"name:{name.casefold()}"]
        if ip:
            keys.append(f"ip:{ip}")
        return keys

    def _recent(self, key: str, now: float) -> deque[float]:
        q = self._fails.get(key)
        if q is None:
            return deque()
        while q and q[0] <= now - self.window_s:
            q.popleft()
        if not q:
            del self._fails[key]
        return q

    def check(self, name: str, ip: str | None) -> ThrottleDecision:
        """The decision for an attempt now (does not count it): the stricter of the name's and
        the IP's."""
        now = self.clock()
        limits = ((self.free_failures, self.lockout_failures),) + (
            (self.ip_free_failures, self.ip_lockout_failures),
        ) * (len(self._keys(name, ip)) - 1)
        decisions = [
            self._decide(self._recent(k, now), free, lockout, now)
            for k, (free, lockout) in zip(self._keys(name, ip), limits, strict=True)
        ]
        refused = [d.retry_after_s for d in decisions if d.retry_after_s is not None]
        if refused:
            return ThrottleDecision(retry_after_s=max(refused))
        return max(decisions, key=lambda d: d.delay_s)

    def _decide(self, q: deque[float], free: int, lockout: int, now: float) -> ThrottleDecision:
        n = len(q)
        if n >= lockout:
            frees_at = q[n - lockout] + self.window_s
            return ThrottleDecision(retry_after_s=max(1, math.ceil(frees_at - now)))
        if n >= free:
            k = n - free
            return ThrottleDecision(delay_s=min(self.max_delay_s, self.base_delay_s * 2.0**k))
        return ThrottleDecision()

    def attempt(self, name: str, ip: str | None) -> ThrottleDecision:
        """Decide on an attempt and, unless refused, count it as a failure until it succeeds.

        Counting before the password check means concurrent guesses see each other.
        """
        decision = self.check(name, ip)
        if decision.retry_after_s is None:
            now = self.clock()
            for k in self._keys(name, ip):
                self._fails[k].append(now)
        return decision

    def succeeded(self, name: str, ip: str | None) -> None:
        """The admitted attempt succeeded: clear the name's failures, withdraw it from the IP's."""
        keys = self._keys(name, ip)
        self._fails.pop(keys[0], None)
        for k in keys[1:]:
            q = self._fails.get(k)
            if q:
                q.pop()
                if not q:
                    del self._fails[k]
