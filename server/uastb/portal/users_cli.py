"""Account administration from the command line (`uastb users ...`) and first-run bootstrap."""

from __future__ import annotations

import argparse
import getpass
import os
import sys
from pathlib import Path
from typing import TextIO

from argon2 import PasswordHasher
from sqlalchemy import select

from uastb.portal import security
from uastb.portal.db import DB_FILENAME, Database, User, find_user, user_count, valid_name
from uastb.portal.roles import Role

BOOTSTRAP_NAME = "instructor"
DATA_DIR_ENV = "UASTB_DATA_DIR"


class UsersError(ValueError):
    """A users command could not be carried out (bad name, role, password; unknown user...)."""


def _role(role: str) -> Role:
    try:
        return Role(role)
    except ValueError:
        raise UsersError(f"unknown role '{role}' (one of: {', '.join(Role)})") from None


def _policy(password: str) -> None:
    try:
        security.check_password_policy(password)
    except security.PasswordPolicyError as exc:
        raise UsersError(str(exc)) from None


def _open(data_dir: Path) -> Database:
    db = Database.in_dir(data_dir)
    db.create_all()
    return db


def add_user(
    data_dir: Path,
    name: str,
    role: str,
    password: str,
    hasher: PasswordHasher = security.DEFAULT_HASHER,
) -> None:
    """Create account `name` with `role` and `password` in the portal database under data_dir."""
    if not valid_name(name):
        raise UsersError(f"invalid user name '{name}'")
    r = _role(role)
    _policy(password)
    db = _open(data_dir)
    try:
        with db.session() as s:
            if find_user(s, name) is not None:
                raise UsersError(f"user '{name}' exists")
            s.add(User(name=name, role=r, password_hash=security.hash_password(password, hasher)))
    finally:
        db.dispose()


def set_password(
    data_dir: Path, name: str, password: str, hasher: PasswordHasher = security.DEFAULT_HASHER
) -> None:
    """Set a new password for `name` and revoke all its logins."""
    _policy(password)
    db = _open(data_dir)
    try:
        with db.session() as s:
            user = find_user(s, name)
            if user is None:
                raise UsersError(f"no user '{name}'")
            user.password_hash = security.hash_password(password, hasher)
            security.revoke_all(s, user.id)
    finally:
        db.dispose()


def list_users(data_dir: Path) -> list[tuple[str, Role, bool]]:
    """(name, role, disabled) of every account, by name."""
    db = _open(data_dir)
    try:
        with db.session() as s:
            rows = s.scalars(select(User).order_by(User.name)).all()
            return [(u.name, u.role, u.disabled) for u in rows]
    finally:
        db.dispose()


def bootstrap_instructor(
    db: Database, hasher: PasswordHasher = security.DEFAULT_HASHER
) -> str | None:
    """On first run (no accounts at all) create "instructor" with a generated password and return
    it for the caller to print once; otherwise None."""
    db.create_all()
    with db.session() as s:
        if user_count(s) > 0:
            return None
        password = security.new_password()
        s.add(
            User(
                name=BOOTSTRAP_NAME,
                role=Role.INSTRUCTOR,
                password_hash=security.hash_password(password, hasher),
            )
        )
    return password


def _read_password(stdin: TextIO) -> str:
    if stdin.isatty():
        return getpass.getpass("password: ", stream=sys.stderr).strip()
    return stdin.readline().strip()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uastb users", description="Manage portal accounts.")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help=f"portal data directory (default: ${DATA_DIR_ENV} or ./data)",
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    add = sub.add_parser("add", help="add an account (password read from stdin)")
    add.add_argument("name")
    add.add_argument("--role", required=True, choices=[str(r) for r in Role])
    sub.add_parser("list", help="list accounts")
    pw = sub.add_parser("passwd", help="set an account's password (read from stdin)")
    pw.add_argument("name")
    return p


def users_main(
    argv: list[str],
    data_dir: Path | None = None,
    stdin: TextIO | None = None,
    stdout: TextIO | None = None,
) -> int:
    """`users add NAME --role ROLE` | `users list` | `users passwd NAME`; returns an exit code.

    argv may start with "users". data_dir (from the caller's Settings) wins over --data-dir,
    then $UASTB_DATA_DIR, then ./data. Passwords come from stdin (one line, stripped).
    """
    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    if argv[:1] == ["users"]:
        argv = argv[1:]
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    root = data_dir or args.data_dir or Path(os.environ.get(DATA_DIR_ENV, "data"))
    if args.cmd != "add" and not (Path(root) / DB_FILENAME).is_file():
        print(
            f"uastb users: no portal database in {Path(root).resolve()} (pass the --data-dir"
            " that `uastb serve` uses, or set $UASTB_DATA_DIR)",
            file=sys.stderr,
        )
        return 2
    try:
        if args.cmd == "passwd" and args.name not in {n for n, _r, _d in list_users(root)}:
            raise UsersError(f"no user {args.name!r}")
        if args.cmd == "add":
            add_user(root, args.name, args.role, _read_password(stdin))
            print(f"added {args.name} ({args.role})", file=stdout)
        elif args.cmd == "passwd":
            set_password(root, args.name, _read_password(stdin))
            print(f"password set for {args.name}", file=stdout)
        else:
            for name, role, disabled in list_users(root):
                flag = "\tdisabled" if disabled else ""
                print(f"{name}\t{role}{flag}", file=stdout)
    except UsersError as exc:
        print(f"uastb users: {exc}", file=sys.stderr)
        return 1
    return 0
