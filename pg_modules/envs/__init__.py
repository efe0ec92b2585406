"""Environments: one factory from the env config (:func:`make_env`), and Pong from pixels.

Example:
    >>> from pg_modules.envs import make_env, BACKENDS
    >>> BACKENDS
    ('gym', 'pong')
"""

from pg_modules.envs.factory import BACKENDS, make_env

__all__ = ["BACKENDS", "make_env"]
