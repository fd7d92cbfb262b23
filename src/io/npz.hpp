// Owns: reading and writing NumPy .npz archives (a zip of .npy members): members stored or deflated are
// read (zlib), members are written stored (uncompressed); the archive is written through a temporary file
// and renamed. Member arrays are float32 on the host (bool and integer members are converted), as in npy.hpp.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "io/npy.hpp"

namespace vgr::io {

// Every member of the archive by name without the ".npy" suffix. Throws InputError naming the file on a
// malformed archive or member.
std::map<std::string, NpyArray> read_npz(const std::string& path);

// One member to write: its dtype on disk ("f4", "b1" for bool, "i4") and its values.
struct NpzMember {
    std::string name;  // without ".npy"
    std::vector<size_t> shape;
    std::vector<float> data;
    std::string dtype = "f4";
};
void write_npz(const std::string& path, const std::vector<NpzMember>& members);

}  // namespace vgr::io
