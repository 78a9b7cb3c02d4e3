"""Importers that turn other motion formats into the capture format (see motion.capture)."""
