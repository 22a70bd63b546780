#pragma once
// The libpng and libjpeg error hooks the scene reader (scene.cpp, decoding) and the picture writer
// (viz.cpp, encoding) share. A library error copies its message into a CodecError and ends the
// library call through longjmp back to the setjmp of the function that started it, which holds no
// C++ object with a destructor between the two; that function returns false and its caller throws
// dvr::Error with the message. Warnings and trace messages are not printed.
// jpeglib.h needs FILE and size_t declared before it.
// clang-format off
#include <csetjmp>
#include <cstdio>
#include <jpeglib.h>
#include <png.h>
// clang-format on

namespace dvr::codec {

struct CodecError {
  char message[JMSG_LENGTH_MAX > 256 ? JMSG_LENGTH_MAX : 256] = {};
};

// libpng: pass the CodecError as the error pointer of png_create_read_struct / _write_struct,
// with these two hooks.
inline void png_on_error(png_structp png, png_const_charp msg) {
  CodecError* e = static_cast<CodecError*>(png_get_error_ptr(png));
  std::snprintf(e->message, sizeof e->message, "%s", msg);
  png_longjmp(png, 1);
}
inline void png_on_warning(png_structp, png_const_charp) {}

// libjpeg: the error manager of one (de)compression; setjmp(jump) before the first library call.
struct JpegErrors {
  jpeg_error_mgr pub;
  std::jmp_buf jump;
  CodecError* error = nullptr;
};

inline void jpeg_on_error(j_common_ptr c) {
  JpegErrors* e = reinterpret_cast<JpegErrors*>(c->err);
  char msg[JMSG_LENGTH_MAX] = {};
  (*c->err->format_message)(c, msg);
  std::snprintf(e->error->message, sizeof e->error->message, "%s", msg);
  std::longjmp(e->jump, 1);
}
inline void jpeg_on_message(j_common_ptr, int) {}

// The manager to set as cinfo.err: the library's defaults with the hooks above.
inline jpeg_error_mgr* jpeg_errors(JpegErrors* e, CodecError* error) {
  jpeg_std_error(&e->pub);
  e->pub.error_exit = jpeg_on_error;
  e->pub.emit_message = jpeg_on_message;
  e->error = error;
  return &e->pub;
}

}  // namespace dvr::codec
