"""The standard constraint library.

Every ``*.py`` file here is an ordinary constraint_lab plugin written only against the public
API.  In the wheel this folder is the package ``constraint_lab.library``; its files are loaded
by path, like any user's plugins folder.
"""
