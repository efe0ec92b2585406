"""The application: ``train.py``'s Hydra run on top of the library.

:mod:`~pg_modules.app.train` (the entry), :mod:`~pg_modules.app.trainers` (the training loops),
:mod:`~pg_modules.app.algorithms` (what each ``algo=`` builds), :mod:`~pg_modules.app.builders`
(envs and networks from their config groups), :mod:`~pg_modules.app.schemas` and
:mod:`~pg_modules.app.config` (config validation), :mod:`~pg_modules.app.sweeps`,
:mod:`~pg_modules.app.report` and :mod:`~pg_modules.app.diagnostics`.
"""
