# handeye_set_warnings(target): the project's warning set, PRIVATE to the target.
function(handeye_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                           -Wno-sign-conversion -Wnon-virtual-dtor
                                           # GCC 12 reports std::string concatenation as
                                           # overlapping memcpy (GCC bug 105329): a false positive.
                                           $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
  if(HANDEYE_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

if(HANDEYE_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

if(HANDEYE_SANITIZE)
  add_compile_options(-fsanitize=${HANDEYE_SANITIZE} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${HANDEYE_SANITIZE})
  if(HANDEYE_SANITIZE MATCHES "undefined")
    add_compile_options(-fno-sanitize-recover=undefined)  # a finding fails the test
  endif()
  if(HANDEYE_SANITIZE MATCHES "thread")
    # ThreadSanitizer does not model standalone fences; Boost.Asio's fenced blocks only add
    # fences around handlers that its mutexes already order.
    add_compile_definitions(BOOST_ASIO_DISABLE_FENCED_BLOCK)
  endif()
endif()
