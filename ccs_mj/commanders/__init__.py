"""Commanders behind the Tick → Command port: the open loop and the chained-form tracker with replanning."""
