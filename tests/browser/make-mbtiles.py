"""Writes a small MBTiles file (the MBTiles 1.3 layout: metadata and tiles
tables, TMS rows) of plain PNG tiles around a point, as a lake's offline map
would be: `python3 make-mbtiles.py OUT LAT LON`. The tiles are a pale green
with a darker border, so that a test (and a person) can see them drawn."""
import math
import sqlite3
import struct
import sys
import zlib


def png(w, h, pixel):
    rows = b"".join(b"\x00" + b"".join(bytes(pixel(x, y)) for x in range(w)) for y in range(h))
    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    head = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")


def tile_of(lat, lon, z):
    n = 2 ** z
    x = int((lon + 180.0) / 360.0 * n)
    r = math.radians(lat)
    y = int((1.0 - math.asinh(math.tan(r)) / math.pi) / 2.0 * n)
    return x, y


def main(out, lat, lon):
    db = sqlite3.connect(out)
    db.execute("CREATE TABLE metadata (name TEXT, value TEXT)")
    db.execute("CREATE TABLE tiles (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, tile_data BLOB)")
    edge = lambda x, y: (40, 110, 60) if x < 2 or y < 2 else (200, 232, 205)
    data = png(256, 256, edge)
    zooms = range(15, 19)
    for z in zooms:
        cx, cy = tile_of(lat, lon, z)
        for x in range(cx - 2, cx + 3):
            for y in range(cy - 2, cy + 3):
                db.execute("INSERT INTO tiles VALUES (?, ?, ?, ?)", (z, x, 2 ** z - 1 - y, data))
    d = 0.01
    meta = {"name": "test lake", "format": "png", "minzoom": str(min(zooms)), "maxzoom": str(max(zooms)),
            "bounds": f"{lon - d},{lat - d},{lon + d},{lat + d}", "attribution": "test tiles <b>not bold</b>"}
    db.executemany("INSERT INTO metadata VALUES (?, ?)", meta.items())
    db.commit()


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), float(sys.argv[3]))
