"""Env-side extensions registered under LeRobot's own env type names (see ``metaworld``)."""
