"""Sources of commands behind one interface: keyboard, 3D mouse, scripted experts and trained
policies. Imports `learn`, `data`, `sim` and `utils`; never the world's owners above it.
"""
