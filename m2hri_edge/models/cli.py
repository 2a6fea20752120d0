"""``m2hri models list | install | verify``: the model manager on the command line.

Errors print one line ``m2hri models ACTION: what went wrong`` on stderr and exit 2 for bad input, 1 for a
failed download or check; nothing is left half installed.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from m2hri_edge.cli import help_handler
from m2hri_edge.models.errors import ManifestError, ModelError, UnknownModelError
from m2hri_edge.models.files import MODELS_DIR_ENV
from m2hri_edge.models.manifest import MANIFEST_ENV, ROLES, Manifest, load_manifest
from m2hri_edge.models.store import ModelStore, models_for_config
from m2hri_edge.models.wheels import WHEEL_CACHE_ENV
from m2hri_wire.settings import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Adds ``m2hri models list|install|verify``."""
    models = subparsers.add_parser("models", help="list, install and verify local model files")
    models.add_argument("--models-dir", help=f"models directory (default: ${MODELS_DIR_ENV} or repo models/)")
    models.add_argument(
        "--manifest", help=f"manifest file (default: ${MANIFEST_ENV} or models/manifest.toml)"
    )
    sub = models.add_subparsers(dest="models_command", metavar="ACTION")

    p = sub.add_parser("list", help="every manifest model with its role, size and installed state")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("install", help="install models offline from the manifest's sources")
    p.add_argument("names", nargs="*", metavar="NAME", help="manifest model names")
    p.add_argument("--all", action="store_true", help="every model in the manifest")
    p.add_argument("--role", choices=ROLES, action="append", help="every model of this role (repeatable)")
    p.add_argument(
        "--config", action="append", metavar="TOML", help="the models a config file needs (repeatable)"
    )
    p.add_argument(
        "--from",
        dest="from_paths",
        action="append",
        default=[],
        metavar="PATH",
        help="a file, or a folder holding the model under its manifest path, tried first",
    )
    p.add_argument(
        "--find-links",
        action="append",
        default=[],
        metavar="DIR",
        help="passed to pip download: a local folder (or URL) of wheels",
    )
    p.add_argument("--no-index", action="store_true", help="passed to pip download: use only --find-links")
    p.add_argument(
        "--wheel-cache",
        help=f"where downloaded wheels are kept (default: ${WHEEL_CACHE_ENV} or ~/.cache/m2hri/wheels)",
    )
    p.add_argument("--drop-wheels", action="store_true", help="delete the wheels this install downloaded")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_install)

    p = sub.add_parser("verify", help="rehash installed models fully against the manifest")
    p.add_argument("names", nargs="*", metavar="NAME", help="default: every installed model")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_verify)

    models.set_defaults(func=help_handler(models))


def _store_from_args(args: argparse.Namespace, **kw: Any) -> ModelStore:
    manifest = load_manifest(args.manifest) if args.manifest else load_manifest()
    return ModelStore(manifest, args.models_dir or None, **kw)


def _fail(action: str, exc: BaseException) -> int:
    """One line on stderr; exit 2 for what the user gave wrong (a name, a manifest, a config, the
    arguments), 1 for what failed on the way (a download, a checksum)."""
    print(f"m2hri models {action}: {exc}", file=sys.stderr)
    return 2 if isinstance(exc, (UnknownModelError, ManifestError, ConfigError, ValueError)) else 1


def _fmt_size(n: int) -> str:
    return f"{n / 1e6:,.0f} MB" if n >= 1e6 else f"{n / 1e3:,.0f} kB"


def _cmd_list(args: argparse.Namespace) -> int:
    try:
        store = _store_from_args(args)
    except ModelError as exc:
        return _fail("list", exc)
    rows = [("NAME", "ROLE", "SIZE", "STATE", "PATH")]
    for name in store.manifest.names:
        st = store.status(name)
        rows.append((name, st.entry.role, _fmt_size(st.entry.size), st.state, str(st.path)))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4])
    return 0


def _selected_names(args: argparse.Namespace, manifest: Manifest) -> list[str]:
    names = list(args.names)
    for n in names:
        manifest[n]  # raises with the list of known names
    if args.all:
        names += manifest.names
    for role in args.role or ():
        names += [e.name for e in manifest.entries if e.role == role]
    for cfg in args.config or ():
        names += models_for_config(cfg, manifest)
    return list(dict.fromkeys(names))


def _cmd_install(args: argparse.Namespace) -> int:

    pip_args: list[str] = []
    for link in args.find_links:
        pip_args += ["--find-links", link]
    if args.no_index:
        pip_args.append("--no-index")
    try:
        store = _store_from_args(
            args, wheel_cache=args.wheel_cache, pip_args=pip_args, keep_wheels=not args.drop_wheels
        )
        names = _selected_names(args, store.manifest)
        if not names:
            if args.config:
                print("the config needs no model from the manifest")
                return 0
            return _fail("install", ValueError("name at least one model, or use --all, --role or --config"))
        paths = store.install(
            names,
            progress=not args.no_progress,
            extra_paths=args.from_paths,
            log=lambda msg: print(msg, file=sys.stderr),
        )
    except (ModelError, ConfigError) as exc:
        return _fail("install", exc)
    for name, path in zip(names, paths, strict=True):
        print(f"{name}\t{path}")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    try:
        store = _store_from_args(args)
        names = list(args.names) or [n for n in store.manifest.names if store.path_of(n).exists()]
        for n in names:
            store.manifest[n]
    except ModelError as exc:
        return _fail("verify", exc)
    if not names:
        print(f"no model is installed in {store.models_dir}")
        return 0
    bad = 0
    for n in names:
        st = store.verify(n, progress=not args.no_progress)
        print(f"{n}\t{st.state}" + (f"\t{st.detail}" if st.detail else ""))
        bad += st.state != "verified"
    if bad:
        print(f"m2hri models verify: {bad} of {len(names)} model(s) failed", file=sys.stderr)
    return 1 if bad else 0
