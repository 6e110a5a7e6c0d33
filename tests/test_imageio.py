from pathlib import Path

import cv2
import numpy as np
import pytest

from blurmeter.imageio import IMAGE_EXTENSIONS, ImageReadError, is_image_path, read_image


def _rgb_image():
    # Distinct R, G, B values so a BGR/RGB swap cannot go unnoticed.
    img = np.zeros((12, 16, 3), np.uint8)
    img[..., 0] = 200
    img[..., 1] = 100
    img[..., 2] = 10
    img[3:6, 4:9] = (5, 250, 128)
    return img


def _write(path: Path, img, ext=None):
    ok, buf = cv2.imencode(ext or path.suffix, img)
    assert ok
    path.write_bytes(buf.tobytes())
    return path


def _write_rgb(path: Path, rgb):
    return _write(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _reason(path):
    with pytest.raises(ImageReadError) as info:
        read_image(path)
    assert info.value.path == Path(path)
    return info.value


@pytest.mark.parametrize("ext", [".png", ".bmp", ".tif"])
def test_lossless_formats_return_rgb_in_rgb_order(tmp_path, ext):
    rgb = _rgb_image()
    out = read_image(_write_rgb(tmp_path / f"a{ext}", rgb))
    assert out.dtype == np.uint8 and out.shape == (12, 16, 3)
    np.testing.assert_array_equal(out, rgb)


def test_jpeg_colour_order_is_rgb(tmp_path):
    out = read_image(_write_rgb(tmp_path / "a.jpg", _rgb_image()))
    # Background: R=200 > G=100 > B=10 survives JPEG loss.
    r, g, b = out[0, 0].astype(int)
    assert r > g > b


def test_greyscale_file_is_2d(tmp_path):
    grey = np.arange(12 * 16, dtype=np.uint8).reshape(12, 16)
    out = read_image(_write(tmp_path / "g.png", grey))
    assert out.shape == (12, 16)
    np.testing.assert_array_equal(out, grey)


def test_sixteen_bit_is_kept_at_its_own_precision(tmp_path):
    img16 = np.array([[0, 257, 65535, 32896, 4095, 1]], np.uint16)
    out = read_image(_write(tmp_path / "d.png", img16))
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, img16)


def test_twelve_bit_data_in_a_sixteen_bit_file_measures_like_the_full_scale_frame(tmp_path):
    from blurmeter.pipeline import analyze
    from blurmeter.sim import render_frame

    rgb = render_frame(0.6, seed=3).image
    twelve = np.round(rgb.astype(float) * 4095 / 255).astype(np.uint16)  # 0..4095, LSB-aligned
    full = analyze(twelve * 16)                                # the same data, MSB-aligned
    out = read_image(_write_rgb(tmp_path / "f12.png", twelve))
    np.testing.assert_array_equal(out, twelve)
    assert out.dtype == np.uint16 and int(out.max()) <= 4095
    got = analyze(out)
    # Through 8 bits (x / 257) this frame kept 16 grey levels and measured ~13 px.
    assert abs(got.maq - full.maq) < 0.2 and got.maq > 25
    assert got.valid["maq"] == pytest.approx(full.valid["maq"], abs=0.01)


def test_alpha_channel_is_dropped(tmp_path):
    rgba = np.zeros((4, 5, 4), np.uint8)
    rgba[..., :3] = _rgb_image()[:4, :5]
    rgba[..., 3] = 7
    bgra = cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA)
    out = read_image(_write(tmp_path / "a.png", bgra))
    np.testing.assert_array_equal(out, rgba[..., :3])


def test_non_ascii_path(tmp_path):
    folder = tmp_path / "ภาพ données"
    folder.mkdir()
    out = read_image(_write_rgb(folder / "ความเร็ว 0.5.png", _rgb_image()))
    assert out.shape == (12, 16, 3)


def test_content_decides_format_not_extension(tmp_path):
    # A PNG saved with a .jpg name must still be read.
    path = _write(tmp_path / "actually_png.jpg", cv2.cvtColor(_rgb_image(), cv2.COLOR_RGB2BGR), ".png")
    np.testing.assert_array_equal(read_image(path), _rgb_image())


def test_missing_file(tmp_path):
    err = _reason(tmp_path / "nope.jpg")
    assert err.kind == "missing" and "no such file" in err.reason
    assert "nope.jpg" in str(err)


def test_permission_denied(tmp_path, monkeypatch):
    # Tests may run as root, where chmod 000 does not block reading; simulate
    # the OS refusal instead.
    path = _write_rgb(tmp_path / "locked.png", _rgb_image())

    def refuse(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", refuse)
    err = _reason(path)
    assert err.kind == "permission" and "permission denied" in err.reason


def test_directory_is_not_an_image(tmp_path):
    (tmp_path / "d.jpg").mkdir()
    assert _reason(tmp_path / "d.jpg").kind == "not-a-file"


def test_empty_file(tmp_path):
    path = tmp_path / "empty.jpg"
    path.write_bytes(b"")
    err = _reason(path)
    assert err.kind == "empty" and "empty" in err.reason


def test_text_file_is_not_an_image(tmp_path):
    path = tmp_path / "notes.jpg"
    path.write_text("velocity 0.5 m/s\n")
    err = _reason(path)
    assert err.kind == "not-an-image" and "signature" in err.reason


def test_truncated_jpeg(tmp_path):
    rng = np.random.default_rng(1)
    img = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    data = buf.tobytes()
    for cut in (2, len(data) // 3):
        path = tmp_path / f"cut{cut}.jpg"
        path.write_bytes(data[:-cut])
        err = _reason(path)
        assert err.kind == "truncated", cut
        assert "FF D9" in err.reason


def test_jpeg_with_trailer_after_eoi_is_read(tmp_path):
    # Some cameras append vendor data after the end-of-image marker.
    ok, buf = cv2.imencode(".jpg", _rgb_image())
    path = tmp_path / "trailer.jpg"
    path.write_bytes(buf.tobytes() + b"VENDOR-TRAILER\x00\x01")
    assert read_image(path).shape == (12, 16, 3)


def test_corrupt_png(tmp_path):
    ok, buf = cv2.imencode(".png", _rgb_image())
    data = bytearray(buf.tobytes())
    path = tmp_path / "broken.png"
    path.write_bytes(bytes(data[: len(data) // 2]))
    err = _reason(path)
    assert err.kind == "corrupt" and "PNG" in err.reason


def test_corrupt_jpeg_body(tmp_path):
    # Valid SOI/SOS/EOI framing around garbage headers: not truncated, corrupt.
    path = tmp_path / "garbage.jpg"
    path.write_bytes(b"\xff\xd8\xff\xe0" + b"\x00\x02" + b"\x13" * 40 + b"\xff\xda" + b"\x00" * 20 + b"\xff\xd9")
    assert _reason(path).kind == "corrupt"


def test_webp_is_unsupported(tmp_path):
    path = tmp_path / "x.webp"
    path.write_bytes(b"RIFF\x24\x00\x00\x00WEBPVP8 " + b"\x00" * 32)
    err = _reason(path)
    assert err.kind == "unsupported" and "WebP" in err.reason


def test_float_tiff_is_unsupported(tmp_path):
    path = _write(tmp_path / "f.tif", np.full((4, 4), 0.5, np.float32))
    err = _reason(path)
    assert err.kind == "unsupported" and "float" in err.reason


def test_gif_reads_or_fails_clearly(tmp_path):
    # Whether OpenCV decodes GIF depends on the build; either outcome must be
    # a usable image or a specific "unsupported" error, never a crash.
    grey = np.full((8, 8, 3), 90, np.uint8)
    gif = tmp_path / "a.gif"
    try:
        ok, buf = cv2.imencode(".gif", grey)
    except cv2.error:
        ok = False
    if not ok:
        pytest.skip("this OpenCV build cannot write GIF")
    gif.write_bytes(buf.tobytes())
    try:
        out = read_image(gif)
    except ImageReadError as err:
        assert err.kind == "unsupported" and "GIF" in err.reason
    else:
        assert out.shape[:2] == (8, 8)


def test_undecodable_gif_names_gif(tmp_path):
    gif = tmp_path / "bad.gif"
    gif.write_bytes(b"GIF89a\x08\x00\x08\x00\x80\x00\x00" + b"\x13" * 20)
    err = _reason(gif)
    assert err.kind == "unsupported" and "GIF" in err.reason


def test_image_extensions_case_insensitive():
    assert {".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tif", ".tiff"} == set(IMAGE_EXTENSIONS)
    assert is_image_path("A/B/0.5.JPG") and is_image_path("x.TiFf")
    assert not is_image_path("manifest.csv") and not is_image_path("x.webp")


def test_error_is_picklable():
    import pickle

    err = pickle.loads(pickle.dumps(ImageReadError("a.jpg", "empty file (0 bytes)", "empty")))
    assert err.kind == "empty" and err.reason == "empty file (0 bytes)"
