"""Scripted reproductions of the papers' experiments (each one command writing JSON, Markdown and figures)."""
