"""Exporters: a composed scene in other tools' formats (USD), apart from the codecs of
``kinesync.io``."""
