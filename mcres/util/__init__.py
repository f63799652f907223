"""Small helpers shared by every stage: atomic files, array padding, the cache folder."""


