"""users create and users token: accounts and API tokens from the shell."""

from __future__ import annotations

import argparse

from app.cli.options import AddCommand, apply_data_dir, data_dir_option


def cmd_users_create(args: argparse.Namespace) -> int:
    import getpass

    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade
    from app.users import service as user_service

    apply_data_dir(args)
    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.resolved_database_url)
    password = args.password
    if args.ask_password:
        password = getpass.getpass(f"password for {args.name}: ")
    engine = make_engine(settings.resolved_database_url)
    with make_session_factory(engine)() as session:
        existing = user_service.get_by_name(session=session, name=args.name)
        if args.if_missing and existing is not None:
            # README's first command runs this on every start: a second run is not a failure.
            print(f"{existing.role} {existing.name} exists already: left as it is")
            engine.dispose()
            return 0
        user = user_service.create(
            session=session, name=args.name, role=args.role, password=password
        )
        print(f"created {user.role} {user.name} (id {user.id})")
        if args.token:
            # The token alone on the last line, so scripts can take it with `tail -n 1`.
            print(user_service.issue_token(session=session, user=user, name="cli"))
    engine.dispose()
    return 0


def cmd_users_token(args: argparse.Namespace) -> int:
    from app.config import get_settings
    from app.db import make_engine, make_session_factory
    from app.errors import NotFound
    from app.migrate import upgrade
    from app.users import service as user_service

    apply_data_dir(args)
    settings = get_settings()
    upgrade(settings.resolved_database_url)
    engine = make_engine(settings.resolved_database_url)
    with make_session_factory(engine)() as session:
        user = user_service.get_by_name(session=session, name=args.name)
        if user is None:
            raise NotFound(f"no user {args.name!r}")
        print(user_service.issue_token(session=session, user=user, name=args.label))
    engine.dispose()
    return 0


def add_commands(command: AddCommand, common: argparse.ArgumentParser) -> None:
    users = command("users", "manage users and API tokens").add_subparsers(
        dest="users_command", required=True, metavar="ACTION"
    )
    p = users.add_parser("create", help="create a user", parents=[common])
    p.add_argument("name", help="sign-in name")
    p.add_argument(
        "--role", required=True, choices=["annotator", "researcher", "admin"], help="what they do"
    )
    data_dir_option(p)
    p.add_argument("--password", help="sign-in password (or --ask-password)")
    p.add_argument("--ask-password", action="store_true", help="read the password from the tty")
    p.add_argument("--token", action="store_true", help="also issue an API token (last line)")
    p.add_argument(
        "--if-missing",
        action="store_true",
        help="a user of that name already there is left as it is (exit 0), not an error",
    )
    p.set_defaults(func=cmd_users_create)
    p = users.add_parser("token", help="issue a new API token for a user", parents=[common])
    p.add_argument("name", help="the user's sign-in name")
    data_dir_option(p)
    p.add_argument("--label", default="cli", help="a name for the token (default cli)")
    p.set_defaults(func=cmd_users_token)
