"""`lab certificates`: the rig's TLS certificate authority and certificate (optional TLS)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lab.cli.options import ConfigOpt


def certificates(
    folder: Annotated[
        Path,
        typer.Argument(
            help="Where to write them (made if missing; refused if it holds certificates)."
        ),
    ],
    config: ConfigOpt = None,
) -> None:
    """Make the rig's TLS CA and certificate with openssl, and print the [bus.tls] table that
    uses them. Copy rig.pem, rig.key and ca.pem to each host of the rig; ca.key signs them."""
    from lab.bus.certificates import make
    from lab.bus.config import BusConfig
    from lab.config import load_section

    rig = load_section("bus", BusConfig, config).rig
    paths = make(folder.resolve(), rig)
    typer.echo(
        f'[bus.tls]\nca = "{paths["ca.pem"]}"\ncertificate = "{paths["rig.pem"]}"\n'
        f'key = "{paths["rig.key"]}"'
    )
