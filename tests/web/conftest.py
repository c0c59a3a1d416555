from support import require_module

require_module("fastapi")
