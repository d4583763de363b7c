"""Small file helpers shared by every writer: atomic files (:mod:`iacli.io.atomic`) and
input hashes (:mod:`iacli.io.hashing`). Only the standard library and :mod:`iacli.errors`."""
