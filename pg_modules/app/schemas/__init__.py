"""The config schemas of each config group, read by :func:`pg_modules.app.config.validation.validate`."""
