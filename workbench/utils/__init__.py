"""Helpers every wing may use: errors, atomic files, run folders, worker pools and Ray actors,
argument checks, config parsing, the project's paths, the display check and process memory.
Imports nothing else of the package.
"""
