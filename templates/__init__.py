"""Jinja2 templates of climbgen's generated files (shipped as package data)."""
