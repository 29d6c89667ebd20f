"""Tensegrity Studio's faces: the ``tensegrity`` command line (:mod:`studio.cli`) and, later, the browser studio.

This package only reads and shows what :mod:`structures` computes; importing it pulls in no viser.
"""
