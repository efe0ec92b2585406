"""Envs and networks built from their config groups (``env``, ``network``, ``head``)."""
