"""Built-in plugins. Each module here is registered by the plugin manager exactly
as a third-party plugin would be (see glovedrv.plugins.DEFAULT_PLUGINS)."""
