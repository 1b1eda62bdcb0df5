"""Helpers every wing may use: errors, atomic files, run folders, worker pools, argument checks,
config parsing, the project's paths and the display check. Imports nothing else of the package.
"""
