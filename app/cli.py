"""The ``observa`` command: ``observa serve`` (uvicorn), ``observa worker`` (the jobs of every
API replica, :mod:`app.worker_cli`), ``observa simulate`` (:mod:`app.simulate`),
``observa study`` (:mod:`app.study`), ``observa urdf FILE`` (a URDF's serial chain as the API's
Robot JSON, :mod:`core.urdf`), ``observa keys create|list|revoke`` (API keys in the store of
``OBSERVA_DATABASE_URL``, :mod:`app.access`), ``observa --version``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from app.version import __version__


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows each option's default, except where the help already says it or there
    is none to show (None, a flag's False)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.default is None or action.default is False or "default" in text.lower():
            return text
        return super()._get_help_string(action)


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.serve import header_timeout_protocol
    from app.settings import Settings, SettingsError

    try:
        settings = Settings.from_env()
        if settings.queue == "procrastinate":
            # the check the app makes at start, said in one line before uvicorn starts
            from app.distributed import libpq_url

            libpq_url(settings.database_url)
    except SettingsError as exc:
        print(f"observa serve: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(
            f"observa serve: OBSERVA_QUEUE=procrastinate needs the postgres extra"
            f" (pip install '.[postgres]'): {exc}",
            file=sys.stderr,
        )
        return 2
    uvicorn.run(
        "app.main:app",
        host=args.host,
        port=args.port,
        reload=args.reload,
        workers=None if args.reload else args.workers,
        log_level=args.log_level,
        # Hostile clients: idle keep-alive connections closed, late headers cut (app.serve),
        # late bodies 408 (app.guards), at most max_connections at once (more: 503).
        http=header_timeout_protocol(settings.header_timeout_s),
        timeout_keep_alive=int(max(1, round(settings.keep_alive_s))),
        limit_concurrency=settings.max_connections,
        # The app's own grace (OBSERVA_SHUTDOWN_GRACE_S) ends running work; this is a backstop.
        timeout_graceful_shutdown=int(settings.shutdown_grace_s) + 5,
    )
    return 0


def _keys(args: argparse.Namespace) -> int:
    from app.access import AccessError, KeyStore
    from app.db import Store
    from app.settings import Settings

    store = Store.open(Settings.from_env().database_url)
    try:
        keys = KeyStore(store)
        if args.keys_command == "create":
            try:
                key_id, token = keys.create(args.workspace, args.scope, args.name)
            except AccessError as exc:
                print(f"observa keys create: {exc}", file=sys.stderr)
                return 2
            about = f"key {key_id}: workspace {args.workspace!r}, scope {args.scope!r}"
            print(about, file=sys.stderr)
            print("the token is shown only now (the store keeps a hash of it):", file=sys.stderr)
            print(token)
            return 0
        if args.keys_command == "list":
            print("id\tworkspace\tscope\tname\tcreated_at\trevoked_at")
            for key in keys.list():
                cells = (key["id"], key["workspace"], key["scope"], key["name"] or "-")
                times = (key["created_at"], key["revoked_at"] or "-")
                print("\t".join((*cells, *times)))
            return 0
        if keys.revoke(args.id):
            print(f"key {args.id} revoked", file=sys.stderr)
            return 0
        print(f"observa keys revoke: no active key with id {args.id!r}", file=sys.stderr)
        return 1
    finally:
        store.close()


def _add_keys_parser(commands: argparse._SubParsersAction) -> None:
    from app.access import SCOPES

    keys = commands.add_parser(
        "keys",
        help="manage API keys (in the store of OBSERVA_DATABASE_URL)",
        description="API keys, each of one workspace and one scope (read: GET; write: also "
        "POST and DELETE; admin: everything). Results stored with a key belong to its "
        "workspace. The store keeps a hash of each token, never the token.",
    )
    sub = keys.add_subparsers(dest="keys_command", required=True)
    create = sub.add_parser("create", help="create a key and print its token (once)")
    create.add_argument("--workspace", required=True, help="the key's workspace, e.g. cell-3")
    create.add_argument("--scope", required=True, choices=SCOPES, help="what the key may do")
    create.add_argument("--name", default=None, help="a note saying whose key it is")
    sub.add_parser("list", help="list keys (id, workspace, scope, name, created, revoked)")
    revoke = sub.add_parser("revoke", help="revoke a key: its token gets 401 from now on")
    revoke.add_argument("id", help="the key's id (from 'observa keys list')")
    keys.set_defaults(handler=_keys)


def _urdf(args: argparse.Namespace) -> int:
    import json
    import sys

    from core.errors import InputError
    from core.urdf import load_urdf_file

    try:
        model = load_urdf_file(args.file, base_link=args.base_link, tip_link=args.tip_link)
    except (OSError, InputError) as exc:
        print(f"observa urdf: {exc}", file=sys.stderr)
        return 2
    robot = model.to_dict()
    if not args.with_document:
        robot.pop("urdf", None)
    print(json.dumps(robot, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``observa``."""
    parser = argparse.ArgumentParser(
        prog="observa",
        description="Observability-optimal measurement poses and robot calibration.",
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    serve = commands.add_parser(
        "serve",
        help="serve the HTTP API (configure with OBSERVA_* environment variables)",
        description="Serve app.main:app with uvicorn. Settings come from OBSERVA_* variables "
        "(OBSERVA_DATABASE_URL, OBSERVA_API_KEY, ...; see the README).",
        formatter_class=DefaultsHelpFormatter,
    )
    serve.add_argument("--host", default="127.0.0.1", help="interface (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    serve.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    serve.add_argument("--reload", action="store_true", help="restart on code changes (dev)")
    serve.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug", "trace"],
        help="uvicorn's log level",
    )
    serve.set_defaults(handler=_serve)
    from app import worker_cli

    worker = commands.add_parser(
        "worker",
        help="run the jobs of every API replica (OBSERVA_QUEUE=procrastinate, PostgreSQL)",
        description="Run queued jobs (heavy requests sent with 'Prefer: respond-async') for "
        "every 'observa serve' on the same PostgreSQL store; needs OBSERVA_QUEUE=procrastinate "
        "and OBSERVA_DATABASE_URL=postgresql+psycopg://... (see docs/deploy.md).",
        formatter_class=DefaultsHelpFormatter,
    )
    worker_cli.add_arguments(worker)
    worker.set_defaults(handler=worker_cli.run)
    _add_keys_parser(commands)
    from app import simulate

    sim = commands.add_parser(
        "simulate",
        help="fill in a measuring plan with simulated measurements (try it without a robot)",
        description=simulate.DESCRIPTION,
        formatter_class=DefaultsHelpFormatter,
    )
    simulate.add_arguments(sim)
    sim.set_defaults(handler=simulate.run)
    urdf = commands.add_parser(
        "urdf",
        help="print a URDF's serial chain as the API's Robot JSON (urdf convention)",
        description="Read FILE (a URDF) and print the robot Observa calibrates: the chain from "
        "--base-link (default: the root) to --tip-link (default: the one leaf), fixed joints "
        "folded in. POST it to /v1/robots with {'urdf': ...} to store it with its document.",
        formatter_class=DefaultsHelpFormatter,
    )
    urdf.add_argument("file", help="the URDF file")
    urdf.add_argument("--base-link", default=None, help="first link of the chain")
    urdf.add_argument("--tip-link", default=None, help="last link of the chain")
    urdf.add_argument("--with-document", action="store_true", help="include the document ('urdf')")
    urdf.set_defaults(handler=_urdf)
    # The study's own options are parsed by app.study (imported only when asked for).
    commands.add_parser(
        "study",
        help="run the seed paper's study offline (see 'observa study --help')",
        add_help=False,
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``observa`` console script."""
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if args.command == "study":
        from app import study

        sub = argparse.ArgumentParser(
            prog="observa study",
            description="The seed's study.",
            formatter_class=DefaultsHelpFormatter,
        )
        study.add_arguments(sub)
        study_args = sub.parse_args(rest)
        return int(study.run(study_args))
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    return int(args.handler(args))


if __name__ == "__main__":
    raise SystemExit(main())
