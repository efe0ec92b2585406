"""The Hydra configs, shipped inside the wheel as the package ``pg_modules.conf``
(``pyproject.toml`` maps it onto this folder), so that ``python -m pg_modules.app.train`` runs
without a checkout. Nothing here is Python: see ``config.yaml`` and its groups."""
