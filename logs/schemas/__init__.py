"""Vendored Foxglove JSON Schemas (LocationFix, GeoJSON, Log) as package data; see README.md here."""
