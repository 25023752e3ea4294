"""``fp2 plugins``: what every loaded plugin provides."""

from __future__ import annotations

import json

import typer

from fp2.plugins import get_plugin_manager


def plugins_listing() -> dict[str, list[dict[str, str]]]:
    pm = get_plugin_manager()
    out: dict[str, list[dict[str, str]]] = {}
    for kind in ("backend", "task", "robot"):
        out[kind] = [
            {
                "name": r.spec.name,
                "plugin": r.plugin,
                "distribution": r.distribution,
                "description": r.spec.description,
            }
            for r in pm.list(kind)
        ]
    out["broken"] = [
        {"plugin": b.plugin, "distribution": b.distribution, "reason": b.reason} for b in pm.broken()
    ]
    return out


def register(app: typer.Typer) -> None:
    @app.command()
    def plugins(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
        """List every backend, task and robot, the plugin that provided it, and broken plugins."""
        listing = plugins_listing()
        if as_json:
            typer.echo(json.dumps(listing, indent=2))
            return
        from rich.console import Console
        from rich.table import Table

        table = Table(title="fp2 plugins")
        for col in ("kind", "name", "plugin", "distribution", "description"):
            table.add_column(col)
        broken = listing.pop("broken")
        for kind, rows in listing.items():
            for row in rows:
                table.add_row(kind, row["name"], row["plugin"], row["distribution"], row["description"])
        for row in broken:
            table.add_row("BROKEN", "", row["plugin"], row["distribution"], row["reason"], style="red")
        Console(width=160).print(table)
