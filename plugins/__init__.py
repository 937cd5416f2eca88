"""Built-in plugins. Each registers through the ``metrostand`` entry-point group, like a vendor package."""
