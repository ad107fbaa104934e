"""Hands that ship with nicag, one folder each, registered under the nicag.hands entry-point group."""
