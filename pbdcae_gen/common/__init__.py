"""Pieces every concern uses: error type, atomic writes, run logs, distributed setup."""
