"""``python train.py [algo=...] [env=...] [key=value ...]``: the checkout's entry to
:mod:`pg_modules.train` (the same as ``python -m pg_modules.train``, which works from a wheel)."""

from pg_modules.train import cli

if __name__ == "__main__":
    cli()
