// Directive first in a module: f16 types (the adapter's shader-f16 feature).
enable f16;
