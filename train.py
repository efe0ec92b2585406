"""``python train.py [algo=...] [env=...] [key=value ...]``: the checkout's entry to
:mod:`pg_modules.app.train` (the same as ``python -m pg_modules.app.train``, which works from a wheel)."""

from pg_modules.app.train import cli

if __name__ == "__main__":
    cli()
