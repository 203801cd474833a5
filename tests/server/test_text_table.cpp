// The device table: every key set finds its value, a key not set finds none, and a key set
// again keeps one slot, however many keys collide or the table grows.
#include <catch2/catch.hpp>
#include <string>

#include "server/core/text_table.hpp"

using rinknav::core::text_table;

TEST_CASE("text table: 500 devices found, others not, a device set twice has its last value", "[hub][table]") {
  // GIVEN 500 phones' ids set in turn (the table grows from 16 slots through six doublings)
  text_table<std::size_t> t;
  CHECK(t.find("phone-k0") == nullptr);  // an empty table
  for (std::size_t i = 0; i < 500; ++i) t.assign("phone-k" + std::to_string(i), i);
  // THEN each finds its own, and ids that differ by a character or by their end do not
  REQUIRE(t.size() == 500);
  bool all_found = true;
  for (std::size_t i = 0; i < 500; ++i) {
    const std::size_t* v = t.find("phone-k" + std::to_string(i));
    all_found = all_found && v && *v == i;
  }
  CHECK(all_found);
  CHECK(t.find("phone-k500") == nullptr);
  CHECK(t.find("phone-k") == nullptr);
  CHECK(t.find("Phone-k1") == nullptr);
  CHECK(t.find("") == nullptr);
  // WHEN one is set again THEN it keeps one slot with the new value
  t.assign("phone-k7", 9000);
  CHECK(t.size() == 500);
  REQUIRE(t.find("phone-k7") != nullptr);
  CHECK(*t.find("phone-k7") == 9000);
  CHECK(*t.find("phone-k8") == 8);
}
