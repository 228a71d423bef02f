"""``glovedrv service install|uninstall|status``: a systemd --user unit for the daemon (docs/daemon.md).

The unit goes to ``$XDG_CONFIG_HOME/systemd/user/glovedrv.service`` (default
``~/.config``). systemctl is only run with ``--now`` (and only if it exists);
otherwise the commands to run are printed; ``status`` asks it whether the unit is active.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from glovedrv.errors import UsageError
from glovedrv.logs import unit_for


def register(sub: Any) -> None:
    p = sub.add_parser("service", help="install/uninstall/check a systemd --user unit that runs the daemon at login",
                       description="Writes ~/.config/systemd/user/glovedrv.service (honours XDG_CONFIG_HOME).")
    p.add_argument("action", choices=("install", "uninstall", "status"))
    p.add_argument("--profile", help="hand profile for the service (default: the current one, written into the unit)")
    p.add_argument("--camera", help="camera profile for the service (default: the one setup saved for the profile, "
                                    "else the current one; written into the unit)")
    p.add_argument("--source", help="capture source (default: run's default, the camera profile's camera)")
    p.add_argument("--sink", action="append", metavar="URL", help="sink URL (repeatable)")
    p.add_argument("--instance", default="glovedrv", help="unit/control-socket name (default glovedrv)")
    p.add_argument("--log-file", metavar="PATH", help="append the daemon's output to PATH instead of the journal "
                                                      "(default: the journal, `journalctl --user -u glovedrv.service`)")
    p.add_argument("--force", action="store_true", help="replace an existing unit file")
    p.add_argument("--print", dest="print_only", action="store_true", help="print the unit, write nothing")
    p.add_argument("--now", action="store_true",
                   help="also run systemctl --user (daemon-reload, enable/disable --now) if systemctl exists")
    p.set_defaults(func=run)


def unit_dir(environ: dict[str, str] | None = None) -> Path:
    env = os.environ if environ is None else environ
    base = env.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "systemd" / "user"


unit_name = unit_for  # glovedrv.service, or glovedrv-INSTANCE.service


def systemd_quote(arg: str) -> str:
    """Quote one ExecStart argument for systemd (``%`` and ``$`` are escaped, spaces quoted)."""
    if "\n" in arg or "\r" in arg:
        raise UsageError(f"argument {arg!r} contains a line break; systemd units cannot hold it")
    s = arg.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%").replace("$", "$$")
    if s == arg and s and not any(c in s for c in " \t'\";"):
        return s
    return f'"{s}"'


def exec_args(args: argparse.Namespace) -> list[str]:
    from glovedrv.cli.cmd_run import resolve_profiles

    cmd = [sys.executable, "-m", "glovedrv", "run", "--stats-interval", "60"]
    from glovedrv.profile.store import looks_like_path

    names = resolve_profiles(args.profile, args.camera)
    hand, camera = (str(Path(n).expanduser().resolve()) if looks_like_path(n) else n for n in names)
    cmd += ["--profile", hand, "--camera", camera]  # the service runs in another directory
    if args.source:
        cmd += ["--source", args.source]
    for s in args.sink or ():
        cmd += ["--sink", s]
    if args.instance != "glovedrv":
        cmd += ["--instance", args.instance]
    return cmd


def unit_text(args: argparse.Namespace) -> str:
    lines = [
        "# Written by `glovedrv service install`; remove with `glovedrv service uninstall`.",
        "[Unit]",
        "Description=glovedrv: webcam data glove daemon",
        "After=default.target",
        "",
        "[Service]",
        "Type=simple",
        "ExecStart=" + " ".join(systemd_quote(a) for a in exec_args(args)),
        "ExecReload=/bin/kill -HUP $MAINPID",
        "Restart=on-failure",
        "RestartSec=5",
        "Environment=PYTHONUNBUFFERED=1",
    ]
    if args.log_file:
        path = str(Path(args.log_file).expanduser().resolve())
        lines += [f"StandardOutput=append:{path}", f"StandardError=append:{path}"]
    lines += ["", "[Install]", "WantedBy=default.target", ""]
    return "\n".join(lines)


def _systemctl() -> str | None:
    return shutil.which("systemctl")


def _run_systemctl(exe: str, *argv: str) -> int:
    print("$ systemctl --user " + " ".join(argv))
    return subprocess.run([exe, "--user", *argv], check=False).returncode


def run(args: argparse.Namespace) -> int:
    name = unit_name(args.instance)
    path = unit_dir() / name
    exe = _systemctl()
    if args.action == "install":
        text = unit_text(args)
        if args.print_only:
            print(text, end="")
            return 0
        if path.exists() and not args.force:
            raise UsageError(f"{path}: unit already exists (use --force to replace it)")
        from glovedrv.profile.io import atomic_write_text

        atomic_write_text(path, text)
        print(f"wrote {path}")
        if args.now and exe:
            rc = _run_systemctl(exe, "daemon-reload") or _run_systemctl(exe, "enable", "--now", name)
            return 1 if rc else 0
        print(f"now run: systemctl --user daemon-reload && systemctl --user enable --now {name}")
        if not exe:
            print("(systemctl not found on this machine: start it by hand with the ExecStart line above)")
        return 0
    if args.action == "uninstall":
        if args.now and exe:
            _run_systemctl(exe, "disable", "--now", name)
        if not path.exists():
            print(f"{path}: not installed")
            return 0
        path.unlink()
        print(f"removed {path}")
        if not (args.now and exe):
            print(f"now run: systemctl --user disable --now {name}; systemctl --user daemon-reload")
        else:
            _run_systemctl(exe, "daemon-reload")
        return 0
    # status
    print(f"unit file: {path} ({'installed' if path.exists() else 'not installed'})")
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.startswith("ExecStart="):
                print(line)
    if exe:
        res = subprocess.run([exe, "--user", "is-active", name], capture_output=True, text=True, check=False)
        print(f"systemd: {res.stdout.strip() or res.stderr.strip() or 'unknown'}")
    else:
        print("systemd: systemctl not found; check with "
              f"`systemctl --user status {name}`")
    return 0 if path.exists() else 1
