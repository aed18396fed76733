"""An occupancy grid drawn in metres and written as map_saver writes it (map.yaml + map.pgm: free 254,
occupied 0, unknown 205, trinary mode), for the map scripts beside this one."""
import os

FREE, WALL, UNKNOWN = 254, 0, 205


class Canvas:
    """A `width_m` x `height_m` map of `resolution` m pixels, every pixel free to start with."""

    def __init__(self, width_m, height_m, resolution):
        self.r = resolution
        self.W, self.H = int(round(width_m / resolution)), int(round(height_m / resolution))
        self.img = [[FREE] * self.W for _ in range(self.H)]

    def box(self, x0, y0, x1, y1, v):
        """Fills metres [x0, x1) x [y0, y1), y measured from the top edge."""
        r = self.r
        for y in range(max(0, int(y0 / r)), min(self.H, int(y1 / r))):
            row = self.img[y]
            for x in range(max(0, int(x0 / r)), min(self.W, int(x1 / r))):
                row[x] = v

    def write(self, out, generator, origin):
        """Writes OUT/map.pgm and OUT/map.yaml; the map frame's origin (x, y) in metres is the image's
        lower-left corner. Returns the yaml's path."""
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, "map.pgm"), "wb") as f:
            f.write(b"P5\n# %s\n%d %d\n255\n" % (generator.encode(), self.W, self.H))
            f.write(bytes(v for row in self.img for v in row))
        path = os.path.join(out, "map.yaml")
        with open(path, "w") as f:
            f.write("image: map.pgm\nmode: trinary\nresolution: %g\norigin: [%s, %s, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n" % (self.r, origin[0], origin[1]))
        return path
