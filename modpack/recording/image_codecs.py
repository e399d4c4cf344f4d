"""Image codecs for zarr v3's codec pipeline (one image a chunk), through imagecodecs.

Registered under the names `modpack.jpeg`, `modpack.jpegxl` and `modpack.png`: a reader needs
modpack (or the same registration) installed to decode the frames; the arrays' metadata says
which codec and quality wrote them.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import imagecodecs
from zarr.abc.codec import ArrayBytesCodec
from zarr.core.common import parse_named_configuration
from zarr.registry import register_codec


@dataclass(frozen=True)
class _ImageCodec(ArrayBytesCodec):
    """Encodes a chunk of shape (1, H, W[, C]) as one image; `quality` in [1, 100]."""

    quality: int = 95
    is_fixed_size = False
    NAME = ""

    @classmethod
    def from_dict(cls, data):
        _, config = parse_named_configuration(data, cls.NAME, require_configuration=False)
        return cls(**(config or {}))

    def to_dict(self):
        return {"name": self.NAME, "configuration": {"quality": self.quality}}

    def _encode(self, image):  # pragma: no cover - each codec defines it
        raise NotImplementedError

    def _decode(self, data: bytes):  # pragma: no cover
        raise NotImplementedError

    # imagecodecs releases the GIL: in a worker thread, the frames of one write encode in
    # parallel (zarr runs a batch of chunks concurrently) and the bus threads keep running.
    async def _encode_single(self, chunk, spec):
        array = chunk.as_ndarray_like()
        image = array.reshape(array.shape[1:]) if array.shape[0] == 1 else array
        return spec.prototype.buffer.from_bytes(await asyncio.to_thread(self._encode, image))

    async def _decode_single(self, data, spec):
        image = await asyncio.to_thread(self._decode, data.to_bytes())
        return spec.prototype.nd_buffer.from_ndarray_like(image.reshape(spec.shape))

    def compute_encoded_size(self, input_byte_length, chunk_spec):
        raise NotImplementedError  # variable size: sharding keeps an index


@dataclass(frozen=True)
class JpegCodec(_ImageCodec):
    NAME = "modpack.jpeg"

    def _encode(self, image):
        return imagecodecs.jpeg_encode(image, level=self.quality)

    def _decode(self, data):
        return imagecodecs.jpeg_decode(data)


@dataclass(frozen=True)
class JpegXlCodec(_ImageCodec):
    NAME = "modpack.jpegxl"

    def _encode(self, image):
        # effort 1: the fastest encoder setting (see the README's codec table)
        return imagecodecs.jpegxl_encode(image, level=self.quality, effort=1)

    def _decode(self, data):
        return imagecodecs.jpegxl_decode(data)


@dataclass(frozen=True)
class PngCodec(_ImageCodec):
    NAME = "modpack.png"

    def _encode(self, image):
        return imagecodecs.png_encode(image)

    def _decode(self, data):
        return imagecodecs.png_decode(data)


CODECS: dict[str, type[_ImageCodec]] = {"jpeg": JpegCodec, "jpegxl": JpegXlCodec, "png": PngCodec}
for _cls in CODECS.values():
    register_codec(_cls.NAME, _cls)


def image_codec(name: str, quality: int) -> _ImageCodec:
    """The serializer for RGB frames named by `record.image_codec`."""
    return CODECS[name](quality=int(quality))
